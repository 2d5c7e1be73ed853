"""A swarm's members driven in G contiguous groups, each by a SwarmLink of its own, so that the
client works on one group while the SITL integrates another.

In lock step the client and a fleet process work in turn: the client sends every member's
command, the fleet integrates them and answers them all, then the client controls them all; a
frame costs about the sum of their work. A fleet integrates the frames whose commands are in
after each burst of datagrams it reads (docs/fleet.md), so a client that sends group A's
commands and then controls group B keeps both busy at once (gcs_scripts.swarm.flight runs a
frame as: for each group in turn, collect its bundles, control it, send its commands).

Each group has its own socket (a member's driver is known by the address its commands come
from): its link sets up, resets and releases its members itself. Setup here goes group by
group; every value is an (N,) array over all members in their order, as one SwarmLink gives it.
"""
from __future__ import annotations

import numpy as np

from .codec import Bundles
from .link import SwarmLink

PIPELINE_FROM_MEMBERS = 32
"""Swarms of this many members and more are driven in DEFAULT_GROUPS groups, smaller ones in one:
each group costs the client the controller's fixed ~0.55 ms a frame (numpy calls on (N,)
arrays) and the link's few system calls again, which only a frame of many members hides."""
DEFAULT_GROUPS = 2
"""Groups of a large swarm: measured with bench/fleet.py at N = 100 and 1000 (docs/swarm.md)."""


def default_groups(n: int) -> int:
    """The groups a swarm of n members is driven in unless told."""
    return DEFAULT_GROUPS if n >= PIPELINE_FROM_MEMBERS else 1


def group_slices(n: int, groups: int) -> list[slice]:
    """`groups` contiguous slices of members 0..n-1, their sizes differing by one at most (the
    last ones the larger)."""
    if not 1 <= groups <= n:
        raise ValueError(f"{groups} groups of {n} members: 1 to {n} groups")
    bounds = [n * g // groups for g in range(groups + 1)]
    return [slice(a, b) for a, b in zip(bounds, bounds[1:])]


class GroupedLink:
    """The members at `addresses` ((host, port) each) in `groups` contiguous groups (None:
    default_groups(N)), each a SwarmLink(addresses of the group, timeout_s, retries, batched)
    in `links`, over members `slices` (its messages number the members among all)."""

    def __init__(self, addresses: list[tuple[str, int]], groups: int | None = None, timeout_s: float = 0.5,
                 retries: int = 10, batched: bool | None = None):
        self.addresses = list(addresses)
        self.n = len(self.addresses)
        if len(set(self.addresses)) != self.n:
            raise ValueError("two members share an address")
        self.slices = group_slices(self.n, default_groups(self.n) if groups is None else groups)
        self.links: list[SwarmLink] = []
        try:
            for s in self.slices:
                self.links.append(SwarmLink(self.addresses[s], timeout_s, retries, batched, first=s.start))
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Each group's link closed (its members given up if it drove them)."""
        for link in self.links:
            link.close()

    def __enter__(self) -> "GroupedLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def name(self, i: int) -> str:
        """Member i (of all), as its group's link names it."""
        g = next(g for g, s in enumerate(self.slices) if s.start <= i < s.stop)
        return self.links[g].name(i - self.slices[g].start)

    @property
    def resent(self) -> int:
        """Datagrams sent again, all groups (SwarmLink.resent)."""
        return sum(link.resent for link in self.links)

    @property
    def rejected(self) -> int:
        """Datagrams that were not a whole bundle of the awaited time, all groups (SwarmLink.rejected)."""
        return sum(link.rejected for link in self.links)

    @property
    def foreign(self) -> int:
        """Datagrams from no member of their group's address, all groups (SwarmLink.foreign)."""
        return sum(link.foreign for link in self.links)

    def connect(self) -> np.ndarray:
        """SwarmLink.connect of every group: the (N,) times, us."""
        return np.concatenate([link.connect() for link in self.links])

    def get_params(self, names) -> dict[str, np.ndarray]:
        """{name: (N,) the value each member holds} (SwarmLink.get_params of every group)."""
        names = list(names)
        got = [link.get_params(names) for link in self.links]
        return {name: np.concatenate([g[name] for g in got]) for name in names}

    def set_params(self, values: dict[str, np.ndarray]) -> None:
        """SwarmLink.set_params of every group, each its members' values of the (N,) arrays."""
        for s, link in zip(self.slices, self.links):
            link.set_params({name: np.asarray(v)[s] for name, v in values.items()})

    def reset(self) -> list[Bundles]:
        """SwarmLink.reset of every group: each group's bundles of t = 0."""
        return [link.reset() for link in self.links]
