"""A DDS subscriber to the SITL's /clock and NS/odom through zenoh-bridge-ros2dds (docs/ros2.md
section 5), with Cyclone DDS's Python binding (`pip install cyclonedds`) and the ROS 2 types' DDS
names: it prints each sample's simulated time and, for odometry, the position (m, map ENU).

    python docs/dds_subscriber.py [--namespace /quadsitl/vehicle1] [--domain 0] [--seconds 60]
"""

import argparse
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: array[uint8, 16]


@dataclass
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: str
    node_name: str
    reader_gid_seq: sequence[Gid]
    writer_gid_seq: sequence[Gid]


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid
    node_entities_info_seq: sequence[NodeEntitiesInfo]


def gid(entity) -> Gid:
    return Gid(list(entity.guid.bytes))


QOS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll)
"""Reliable and keep-all: a lock-step SITL publishes frames in bursts faster than real time, which
a keep-last reader (the SITL's own depth, 10) would thin to the last 10 of each burst."""


def t_s(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="/quadsitl/vehicle1")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to listen")
    args = ap.parse_args()
    participant = DomainParticipant(args.domain)
    clock = DataReader(participant, Topic(participant, "rt/clock", Clock), qos=QOS)
    odom = DataReader(participant, Topic(participant, f"rt{args.namespace}/odom", Odometry), qos=QOS)
    # A ROS 2 node's announcement (ros_discovery_info, as every DDS RMW publishes it): the bridge
    # routes a topic to the DDS readers of ROS 2 nodes only.
    info = DataWriter(participant, Topic(participant, "ros_discovery_info", ParticipantEntitiesInfo),
                      qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                              Policy.History.KeepLast(1)))
    info.write(ParticipantEntitiesInfo(gid(participant), [NodeEntitiesInfo("/", "dds_subscriber",
                                                                           [gid(clock), gid(odom)], [])]))
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        for sample in clock.take(N=100):
            print(f"/clock {t_s(sample.clock):.6f}")
        for sample in odom.take(N=100):
            p = sample.pose.pose.position
            print(f"{args.namespace}/odom {t_s(sample.header.stamp):.6f} {p.x:.3f} {p.y:.3f} {p.z:.3f}")
        time.sleep(0.01)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
