"""How a ROS 2 publisher shows itself on Zenoh: rmw_zenoh_cpp's key expressions, liveliness tokens
and sample attachment (ROS 2 Jazzy, rmw_zenoh_cpp 0.2.4 and later), and zenoh-bridge-ros2dds's
keys. Pure functions of names and numbers; docs/ros2.md shows examples of each.

rmw_zenoh (its design document, "Topic and Service name mapping" and "Graph Cache"):
  data key   <domain_id>/<fully qualified topic, without its leading '/'>/<DDS type name>/<type hash>
             e.g. 0/quadsitl/vehicle1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc9...
  token      @ros2_lv/<domain_id>/<zid>/<node id>/<entity id>/<NN|MP>/<enclave>/<namespace>/<node>
             [/<topic>/<DDS type name>/<type hash>/<QoS>] for a publisher (MP), where '/' inside a
             name becomes '%' (the root enclave '/' is '%') and the QoS chunk leaves empty every
             policy that equals rmw_zenoh's default (reliable, volatile, keep-last 42, infinite
             deadline, lifespan and lease, automatic liveliness).
  attachment of each sample: the zenoh-ext serialisation of (sequence number: int64, source
             timestamp: int64 ns since the Unix epoch, publisher GID: 16 bytes), the GID being
             the XXH3-128 hash of the publisher's liveliness token (low 64 bits first, little-endian).
zenoh-bridge-ros2dds routes a Zenoh key <topic without its leading '/'> with a CDR payload to the
DDS topic rt/<topic> and back.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER = "NN", "MP"
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
DEFAULT_DEPTH = 42
"""rmw_zenoh's default history depth: a QoS chunk leaves a depth equal to it empty."""


@dataclass(frozen=True)
class Qos:
    """A publisher's QoS: reliable (else best effort), transient local (else volatile), keep-last
    `depth` (keep-all when depth is 0). Deadline, lifespan and liveliness are left at the default."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10

    def chunk(self) -> str:
        """rmw_zenoh's QoS chunk of a token: '<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,
        <ns>:<liveliness>,<lease s>,<ns>', each policy empty where it is the default (RMW enums:
        reliability 1 reliable, 2 best effort; durability 1 transient local, 2 volatile; history
        1 keep last, 2 keep all)."""
        reliability = "" if self.reliable else "2"
        durability = "1" if self.transient_local else ""
        history = "" if self.depth else "2"
        depth = "" if self.depth in (0, DEFAULT_DEPTH) else str(self.depth)
        return f"{reliability}:{durability}:{history},{depth}:,:,:,,"


MAX_DOMAIN_ID = 232
"""The largest ROS 2 domain id (DDS's port mapping; rmw_zenoh keeps the same range in practice)."""


def domain_id(given: int | None, environ) -> int:
    """`given`, else $ROS_DOMAIN_ID of `environ`, else 0; ValueError unless in 0..MAX_DOMAIN_ID."""
    if given is None:
        text = environ.get("ROS_DOMAIN_ID", "") or "0"
        if not text.isdigit():
            raise ValueError(f"ROS_DOMAIN_ID {text!r}: expected a number 0..{MAX_DOMAIN_ID}")
        return domain_id(int(text), environ)
    if not 0 <= given <= MAX_DOMAIN_ID:
        raise ValueError(f"--ros2-domain-id {given}: must lie in 0..{MAX_DOMAIN_ID}")
    return given


def check_name(name: str, what: str) -> str:
    """A fully qualified ROS 2 name ('/a/b_c'): tokens of letters, digits and '_', none starting
    with a digit. Returns it; raises ValueError naming `what` otherwise."""
    tokens = name.split("/")
    if not name.startswith("/") or name == "/" or not all(_TOKEN.fullmatch(t) for t in tokens[1:]):
        raise ValueError(f"{what} {name!r}: expected /TOKEN[/TOKEN...], tokens of letters, digits and "
                         f"'_' not starting with a digit")
    return name


def default_namespace(prefix: str, name: str, what: str = "the ROS 2 namespace from --zenoh-prefix") -> str:
    """'/PREFIX/NAME' for a Zenoh key prefix and a last token (vehicle<id>, fleet<K>): the prefix's
    '/' chunks kept, every other character ROS 2 names refuse replaced by '_'. Raises ValueError
    naming `what` if that is no valid name (check_name)."""
    chunks = [re.sub(r"\W", "_", chunk) for chunk in [*prefix.split("/"), name]]
    return check_name("/" + "/".join(chunks), what)


def dds_type_name(ros_type: str) -> str:
    """'nav_msgs/msg/Odometry' -> 'nav_msgs::msg::dds_::Odometry_' (the DDS name ROS 2 gives a type)."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    """A name inside one key chunk: '/' -> '%' ('/' alone, the root, is '%')."""
    return name.replace("/", "%")


def data_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The key rmw_zenoh publishes `topic` (fully qualified) on."""
    return f"{domain_id}/{topic.lstrip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def bridge_key(topic: str) -> str:
    """The key zenoh-bridge-ros2dds routes to the DDS topic rt/<topic>."""
    return topic.lstrip("/")


def node_token(domain_id: int, zid: str, namespace: str, node: str, node_id: int = 0) -> str:
    """The liveliness token of a node (entity id = node id) in the root enclave."""
    return f"{ADMIN_SPACE}/{domain_id}/{zid}/{node_id}/{node_id}/{NODE}/%/{mangle(namespace)}/{node}"


def publisher_token(domain_id: int, zid: str, namespace: str, node: str, entity_id: int, topic: str,
                    ros_type: str, type_hash: str, qos: Qos, node_id: int = 0) -> str:
    """The liveliness token of a publisher of `topic` (fully qualified) of node `node`."""
    return (f"{ADMIN_SPACE}/{domain_id}/{zid}/{node_id}/{entity_id}/{PUBLISHER}/%/{mangle(namespace)}/{node}/"
            f"{mangle(topic)}/{dds_type_name(ros_type)}/{type_hash}/{qos.chunk()}")


def gid(token: str) -> bytes:
    """The 16-byte GID rmw_zenoh gives the entity of a liveliness token."""
    import xxhash

    digest = xxhash.xxh3_128_intdigest(token.encode())
    return (digest & (1 << 64) - 1).to_bytes(8, "little") + (digest >> 64).to_bytes(8, "little")


def attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    """The attachment of one sample: int64 LE, int64 LE, then the GID as a zenoh-ext byte sequence
    (its length as a LEB128 varint, 16, then the bytes)."""
    return (sequence_number.to_bytes(8, "little", signed=True)
            + source_timestamp_ns.to_bytes(8, "little", signed=True)
            + bytes((len(source_gid),)) + source_gid)


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an attachment; ValueError if malformed."""
    if len(data) != 33 or data[16] != 16:
        raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes)")
    return (int.from_bytes(data[:8], "little", signed=True), int.from_bytes(data[8:16], "little", signed=True),
            bytes(data[17:]))


def ros_type_of(dds_type: str) -> str:
    """'nav_msgs::msg::dds_::Odometry_' -> 'nav_msgs/msg/Odometry'; ValueError if not of that form."""
    package, kind, dds, name = dds_type.split("::") if dds_type.count("::") == 3 else ("", "", "", "")
    if dds != "dds_" or not name.endswith("_") or not package:
        raise ValueError(f"not a ROS 2 DDS type name: {dds_type!r}")
    return f"{package}/{kind}/{name[:-1]}"


def parse_data_key(key: str) -> tuple[int, str, str, str] | None:
    """(domain id, fully qualified topic, ROS 2 type, type hash) of an rmw_zenoh data key, or None."""
    chunks = key.split("/")
    if len(chunks) < 4 or not chunks[0].isdigit() or not chunks[-1].startswith("RIHS01_"):
        return None
    try:
        ros_type = ros_type_of(chunks[-2])
    except ValueError:
        return None
    return int(chunks[0]), "/" + "/".join(chunks[1:-2]), ros_type, chunks[-1]
