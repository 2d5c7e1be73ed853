"""The world's clock (sitl/world.py) in one process, without sockets: the order of frames across
rates, the strict barrier, resets and spawns that never move the world back, and the
interactive clock's missed ticks, frozen and removed stragglers (a fake wall clock)."""
from __future__ import annotations

import pytest

from sitl.geo import Home
from sitl.telemetry import NullTelemetry
from sitl.world import MemberCore, World
from vehicle import Params, hover_voltage_v

HOVER = (hover_voltage_v(Params().airframe),) * 4


def member(world: World, dt_s: float = 0.01, name: str = "1"):
    params = Params().replace("integration", dt_s=dt_s, h_s=min(dt_s, 0.01))
    return world.add(MemberCore(params, Home(), 1, NullTelemetry()), name)


class FakeClock:
    def __init__(self):
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_strict_world_with_interactions_waits_for_every_member_and_steps_together():
    from vehicle.interactions import InteractionParams
    world = World(InteractionParams(collisions=True))
    a, b = member(world, name="a"), member(world, name="b")
    world.submit(a, HOVER, lambda: None)
    assert world.advance().frames == 0, "b has no command yet: nothing moves"
    assert a.core.t_us == b.core.t_us == 0
    done = []
    world.submit(b, HOVER, lambda: done.append("b"))
    assert world.advance().frames == 2
    assert done == ["b"] and a.core.t_us == b.core.t_us == 10000 and world.now_us == 10000


def test_strict_world_without_interactions_answers_each_member_at_once_but_ticks_only_with_all():
    """No member acts on another: a's frame is integrated and answered as soon as its command is
    in; the tick (its listeners) waits for b, and so does a's next frame."""
    world = World()
    a, b = member(world, name="a"), member(world, name="b")
    ticks, done = [], []
    world.tick_listeners.append(lambda w: ticks.append((a.core.t_us, b.core.t_us)))
    world.submit(a, HOVER, lambda: done.append("a1"))
    assert world.advance().frames == 1 and done == ["a1"] and a.core.t_us == 10000 and b.core.t_us == 0
    assert ticks == [], "the tick waits for b"
    world.submit(a, HOVER, lambda: done.append("a2"))
    assert world.advance().frames == 0, "a's next frame waits for the tick"
    world.submit(b, HOVER, lambda: done.append("b1"))
    assert world.advance().frames == 2
    assert done == ["a1", "b1", "a2"] and ticks == [(10000, 10000)]
    assert (a.core.t_us, b.core.t_us) == (20000, 10000)


def test_each_member_is_answered_as_soon_as_its_frame_is_done_and_a_failing_answer_stops_nothing():
    """One by one, a member's answer goes before the next member steps (its driver goes on
    meanwhile); an answer that raises is logged and the others are still stepped and answered."""
    world = World()
    a, b, c = (member(world, name=n) for n in "abc")
    seen = []

    def broken():
        raise RuntimeError("a bug in a link's answer")

    world.submit(a, HOVER, lambda: seen.append(("a", b.core.t_us)))
    world.submit(b, HOVER, broken)
    world.submit(c, HOVER, lambda: seen.append(("c", c.core.t_us)))
    assert world.advance().frames == 3
    assert seen == [("a", 0), ("c", 10000)], "a answered before b stepped; c stepped and answered after b's failure"
    assert a.core.t_us == b.core.t_us == c.core.t_us == 10000 and world.now_us == 10000
    for m in (a, b, c):
        world.submit(m, HOVER, lambda: None)
    assert world.advance().frames == 3, "the world goes on"


def test_a_frame_whose_integration_failed_goes_again_at_the_next_advance():
    """An error out of one member's frame (a bug) leaves the world consistent: the frames done
    stay done, the failed one is integrated at the next advance, and the tick then completes."""
    world = World()
    a, b = member(world, name="a"), member(world, name="b")
    ticks = []
    world.tick_listeners.append(lambda w: ticks.append(w.now_us))
    integrate, failures = b.core.integrate, [RuntimeError("once")]

    def flaky(volts):
        if failures:
            raise failures.pop()
        integrate(volts)

    b.core.integrate = flaky
    world.submit(a, HOVER, lambda: None)
    world.submit(b, HOVER, lambda: None)
    with pytest.raises(RuntimeError):
        world.advance()
    assert (a.core.t_us, b.core.t_us, ticks) == (10000, 0, [])
    assert world.advance().frames == 1 and b.core.t_us == 10000 and ticks == [10000]


def test_mixed_rates_step_in_the_order_their_frames_end():
    world = World()
    fast, slow = member(world, 0.004, "fast"), member(world, 0.01, "slow")
    ends = []
    world.tick_listeners.append(lambda w: ends.append(w.now_us))
    for _ in range(6):
        for m in (fast, slow):
            if m.pending is None:
                world.submit(m, HOVER, lambda: None)
        world.advance()
    assert ends == sorted(ends), "the world's time never goes back"
    assert ends[:4] == [4000, 8000, 10000, 12000]
    assert fast.world_us >= slow.world_us - 10000 and slow.world_us >= fast.world_us - 4000


def test_a_reset_or_a_late_spawn_starts_at_the_worlds_time():
    world = World()
    a = member(world, name="a")
    for _ in range(5):
        world.submit(a, HOVER, lambda: None)
        world.advance()
    a.core.reset()
    assert a.core.t_us == 0 and a.world_us == 50000
    late = member(world, name="late")
    assert late.world_us == 50000
    world.submit(a, HOVER, lambda: None)
    world.submit(late, HOVER, lambda: None)
    assert world.advance().frames == 2 and world.now_us == 60000


def test_a_removed_member_no_longer_holds_the_world():
    world = World()
    a, b = member(world, name="a"), member(world, name="b")
    world.submit(a, HOVER, lambda: None)
    world.remove(b)
    assert world.advance().frames == 1 and a.core.t_us == 10000


def test_interactive_world_holds_late_commands_counts_misses_and_freezes_then_removes_stragglers():
    clock = FakeClock()
    world = World(realtime=1.0, straggler_s=1.0, clock=clock)
    driven, idle = member(world, name="driven"), member(world, name="idle")
    world.submit(driven, HOVER, lambda: None)
    clock.now_s += 0.0101
    assert world.advance().frames == 2, "one frame each once the wall clock reaches its end"
    assert driven.missed == 0 and idle.missed == 0
    clock.now_s += 0.05
    world.advance()
    assert driven.core.t_us == 60000 == idle.core.t_us
    assert driven.missed == 5, "five frames without a command: held, counted"
    assert idle.missed == 0, "a member never driven free-runs without missing"
    clock.now_s += 1.0
    report = world.advance()
    assert report.frozen == [driven] and driven.frozen
    frozen_at = driven.core.t_us
    clock.now_s += 0.5
    world.advance()
    assert driven.core.t_us == frozen_at, "a frozen member is not stepped"
    assert idle.core.t_us > frozen_at, "the others go on"
    clock.now_s += 0.6
    report = world.advance()
    assert report.removed == [driven] and driven not in world.members


def test_a_frozen_member_thaws_at_the_worlds_time():
    clock = FakeClock()
    world = World(realtime=1.0, straggler_s=1.0, clock=clock)
    a = member(world, name="a")
    world.submit(a, HOVER, lambda: None)
    clock.now_s += 1.2
    world.advance()
    assert a.frozen
    t_frozen = a.core.t_us
    world.submit(a, HOVER, lambda: None)
    assert not a.frozen
    clock.now_s += 0.0101
    world.advance()
    assert a.core.t_us == t_frozen + 10000, "no burst of catch-up frames: its clock moved on"


@pytest.mark.parametrize("dt_s", [0.01, 1 / 1200])
def test_a_member_is_its_single_vehicle_bit_for_bit(dt_s):
    """No interaction on: the world integrates each member exactly as the vehicle alone."""
    from vehicle import Simulation

    world = World()
    a, b = member(world, dt_s, "a"), member(world, 0.004, "b")
    params = Params().replace("integration", dt_s=dt_s, h_s=min(dt_s, 0.01))
    alone = Simulation(params)
    for k in range(50):
        volts = tuple(v + 0.01 * ((k + i) % 5) for i, v in enumerate(HOVER))
        world.submit(a, volts, lambda: None)
        while a.pending is not None:
            if b.pending is None:
                world.submit(b, HOVER, lambda: None)
            world.advance()
        alone.step(volts)
    assert a.core.sim.state == alone.state


def test_two_members_that_meet_get_equal_and_opposite_impulses():
    """Collisions on: two members flying at each other (INIT_VY +-1 m/s, 0.5 m apart east)
    touch; the world's momentum is the same after as before, and they part."""
    from vehicle.interactions import InteractionParams

    world = World(InteractionParams(collisions=True, radius_m=0.3, restitution=0.5))
    cores = []
    for i, (east, ve) in enumerate(((0.0, 1.0), (0.5, -1.0))):
        params = Params().replace("initial", vel_enu_mps=(ve, 0.0, 0.0))
        core = MemberCore(params, Home(), i + 1, NullTelemetry())
        cores.append(world.add(core, str(i), (0.0, east, 0.0)))
    a, b = cores
    contacts = []
    for _ in range(30):
        for m in (a, b):
            world.submit(m, HOVER, lambda: None)
        contacts += world.advance().contacts
    assert len(contacts) >= 1 and {contacts[0][0], contacts[0][1]} == {a, b}
    va, vb = (m.core.sim.vel_enu_mps[0] for m in (a, b))
    assert va < 0 < vb, "they part"
    assert abs(va + vb) < 1e-9, "equal masses: momentum along the line stays zero"


def test_downwash_makes_the_lower_member_sink_faster():
    from vehicle.interactions import InteractionParams

    def sink(downwash: bool) -> float:
        world = World(InteractionParams(downwash=downwash))
        upper = world.add(MemberCore(Params().replace("initial", pos_enu_m=(0.0, 0.0, 3.0)), Home(), 1,
                                     NullTelemetry()), "up")
        lower = world.add(MemberCore(Params(), Home(), 2, NullTelemetry()), "low")
        for _ in range(50):
            for m in (upper, lower):
                world.submit(m, HOVER, lambda: None)
            world.advance()
        return lower.core.sim.pos_enu_m[2]

    assert sink(True) < sink(False) - 1e-4


def test_members_on_the_batch_core_or_one_by_one_give_the_same_bits():
    """The world integrates the frames whose commands came together on the batch core from
    batch_min members on (vehicle.Simulation.step_together): the same bits as one by one, and as
    alone, whatever the sizes of the bursts."""
    from vehicle import Simulation

    def run(batch_min: int, bursts=(7,)):
        world = World(batch_min=batch_min)
        members = [member(world, name=str(i)) for i in range(7)]
        for k in range(40):
            first = 0
            for size in bursts:   # the commands that came before each advance
                for i, m in enumerate(members[first:first + size], first):
                    world.submit(m, tuple(v + 0.02 * ((k + i + r) % 6) for r, v in enumerate(HOVER)), lambda: None)
                assert world.advance().frames == size
                first += size
        return [m.core.sim.state for m in members]

    batched, alone = run(2), run(10 ** 9)
    assert batched == alone
    assert run(2, (3, 4)) == run(2, (2, 5)) == alone, "batches of any size (padded engines), as they come"
    sim = Simulation(Params())
    for k in range(40):
        sim.step(tuple(v + 0.02 * ((k + 3 + r) % 6) for r, v in enumerate(HOVER)))
    assert batched[3] == sim.state


def test_members_that_differ_only_in_their_start_batch_together():
    """Initial states and wind seeds (wind off) are read only at a reset: members that differ in
    them alone (a swarm's members placed apart) share a batch key and step on the batch core, each
    as alone, bit for bit."""
    from vehicle import Simulation

    params = [Params().replace("initial", pos_enu_m=(float(i), -2.0 * i, 1.0 + i), euler_rad=(0.0, 0.0, 0.3 * i))
              .replace("wind", seed=i) for i in range(3)]

    def run(batch_min: int):
        world = World(batch_min=batch_min)
        members = [world.add(MemberCore(p, Home(), 1 + i, NullTelemetry()), str(i)) for i, p in enumerate(params)]
        for k in range(20):
            for i, m in enumerate(members):
                world.submit(m, tuple(v + 0.1 * ((k + i + r) % 4) for r, v in enumerate(HOVER)), lambda: None)
            world.advance()
        return members

    batched = run(2)
    assert len({m.core.batch_key() for m in batched}) == 1
    assert [m.core.sim.state for m in batched] == [m.core.sim.state for m in run(10 ** 9)]
    alone = Simulation(params[2])
    for k in range(20):
        alone.step(tuple(v + 0.1 * ((k + 2 + r) % 4) for r, v in enumerate(HOVER)))
    assert batched[2].core.sim.state == alone.state


def test_the_batch_cores_bundles_are_those_of_each_member_alone():
    """Members stepped together get their state bundles packed together (sitl.bundle.packed_bundles):
    byte for byte what each packs alone, for homes of their own, tilted and moving states, fields
    that saturate (400 m/s does not fit HIL_STATE_QUATERNION's int16 cm/s) and a member held (its
    state left the finite range: its last finite state's bundle)."""
    def run(batch_min: int):
        world = World(batch_min=batch_min)
        members = [world.add(MemberCore(Params(), Home(47.0 + i, 8.0 - 2 * i, 400.0 + i), 1 + i, NullTelemetry()),
                             str(i)) for i in range(4)]
        members[1].core.sim.add_velocity_ned((0.0, 400.0, 0.0))
        members[2].core.sim.add_velocity_ned((3.0, -2.0, 1.5))
        sent = []
        for k in range(30):
            if k == 10:
                members[3].core.sim.add_velocity_ned((2e9, 0.0, 0.0))
            for i, m in enumerate(members):
                volts = tuple(v + 0.3 * ((k + i + r) % 5) for r, v in enumerate(HOVER))
                world.submit(m, volts, lambda m=m: sent.append([payload for _, _, payload in m.core.bundle()]))
            world.advance()
        return sent

    batched, alone = run(2), run(10 ** 9)
    assert len(batched) == 120 and batched == alone
    held, flying = (batched[-1][0][4:], batched[-5][0][4:]), (batched[-2][0][4:], batched[-6][0][4:])
    assert held[0] == held[1] and flying[0] != flying[1], "LOCAL_POSITION_NED's state: member 3 held, 2 flying"


def test_a_member_that_cannot_batch_steps_alone_beside_a_batch():
    """A member with wind on (drawn per vehicle) is integrated alone; the others still batch."""
    world = World(batch_min=2)
    plain = [member(world, name=str(i)) for i in range(3)]
    windy = world.add(MemberCore(Params().replace("wind", enabled=True), Home(), 9, NullTelemetry()), "w")
    assert windy.core.batch_key() is None and plain[0].core.batch_key() is not None
    for _ in range(10):
        for m in (*plain, windy):
            world.submit(m, HOVER, lambda: None)
        assert world.advance().frames == 4
    assert plain[0].core.sim.state == plain[2].core.sim.state != windy.core.sim.state
