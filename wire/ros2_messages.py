"""The SITL's state as standard ROS 2 messages (ROS 2 Jazzy's types, rosbags' type store) and their
CDR bytes (rosbags' serialiser, little-endian, with the 4-byte encapsulation header).

Frames (REP 103 / REP 105, docs/ros2.md): the world frame WORLD_FRAME ("map") is ENU with its origin
at the vehicle's home, the model's own world frame (a fleet's world origin for a fleet member,
whose home lies at its offset from it); the body frame "<name>/base_link" is FLU
(<name> the last token of the vehicle's namespace, so that fleet members' frames differ). The
state is the truth (no estimator, no drift), so the odom frame would coincide with map: odometry
is given in map. IMU and GNSS readings come from sitl.sensors' models (FRD -> FLU here).

TOPICS: (what, topic name relative to the vehicle's namespace or absolute, ROS 2 type).
"""
from __future__ import annotations

import math
from functools import lru_cache

from vehicle import frames

WORLD_FRAME = "map"
TOPICS = (
    ("clock", "/clock", "rosgraph_msgs/msg/Clock"),
    ("tf", "/tf", "tf2_msgs/msg/TFMessage"),
    ("odom", "odom", "nav_msgs/msg/Odometry"),
    ("pose", "pose", "geometry_msgs/msg/PoseStamped"),
    ("imu", "imu", "sensor_msgs/msg/Imu"),
    ("navsat", "navsat", "sensor_msgs/msg/NavSatFix"),
    ("battery", "battery", "sensor_msgs/msg/BatteryState"),
    ("motors", "motors", "sensor_msgs/msg/JointState"),
)
ROS_TYPES = {what: ros_type for what, _, ros_type in TOPICS}


@lru_cache(maxsize=1)
def typestore():
    """rosbags' store of the ROS 2 Jazzy message types."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def type_hash(ros_type: str) -> str:
    """The type's RIHS01 hash (REP 2011) as ROS 2 Jazzy computes it."""
    return typestore().hash_rihs01(ros_type)


def msgdef(ros_type: str) -> str:
    """The type's concatenated .msg definition (an MCAP 'ros2msg' schema)."""
    return typestore().generate_msgdef(ros_type, ros_version=2)[0]


def serialize(message, ros_type: str) -> bytes:
    return bytes(typestore().serialize_cdr(message, ros_type))


def deserialize(data: bytes, ros_type: str):
    return typestore().deserialize_cdr(data, ros_type)


def topic_name(namespace: str, topic: str) -> str:
    """The fully qualified name of a topic of TOPICS in the vehicle's namespace."""
    return topic if topic.startswith("/") else f"{namespace}/{topic}"


def vehicle_frame(namespace: str, frame: str) -> str:
    """'<name>/<frame>' (base_link, gps), <name> the last token of the namespace."""
    return f"{namespace.rsplit('/', 1)[-1]}/{frame}"


class Builder:
    """Builds the messages of one vehicle (namespace `namespace`) from views of its simulation.

    What several messages of one frame share (stamp, headers, pose) is made once per view: the
    messages of a view are built from the same objects, which are never changed afterwards."""

    def __init__(self, namespace: str, origin_enu_m: tuple[float, float, float] | None = None):
        """origin_enu_m: the vehicle's home in map (m, ENU), added to its positions; None: map's
        origin is the home."""
        import numpy as np

        t = typestore().types
        self._t = t
        self._origin = origin_enu_m
        self.body = vehicle_frame(namespace, "base_link")
        self.gps = vehicle_frame(namespace, "gps")
        self._zero9, self._zero36, self._none = np.zeros(9), np.zeros(36), np.zeros(0)
        self._rotor_names: list[str] = []
        self._view = None
        self._shared: dict = {}

    def stamp(self, t_us: int):
        sec, usec = divmod(t_us, 1_000_000)
        return self._t["builtin_interfaces/msg/Time"](sec=sec, nanosec=usec * 1000)

    def header(self, t_us: int, frame_id: str):
        return self._t["std_msgs/msg/Header"](stamp=self.stamp(t_us), frame_id=frame_id)

    def clock(self, t_us: int):
        return self._t["rosgraph_msgs/msg/Clock"](clock=self.stamp(t_us))

    def _of(self, sim, what: str):
        """The shared part `what` ('map' header, 'body' header, 'pose') of the view `sim`."""
        if sim is not self._view:
            self._view, self._shared = sim, {}
        part = self._shared.get(what)
        if part is None:
            part = self._shared[what] = self._make(sim, what)
        return part

    def _make(self, sim, what: str):
        t = self._t
        if what == "pose":
            x, y, z = map(float, sim.pos_enu_m)
            if self._origin is not None:
                x, y, z = x + self._origin[0], y + self._origin[1], z + self._origin[2]
            w, qx, qy, qz = map(float, sim.quat_wxyz_enu_flu)
            return t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                                               orientation=self._quat(w, qx, qy, qz))
        stamp = self._shared.get("stamp") or self._shared.setdefault("stamp", self.stamp(sim.t_us))
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=WORLD_FRAME if what == "map" else self.body)

    def _quat(self, w, x, y, z):
        return self._t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def _vec(self, v):
        x, y, z = map(float, v)
        return self._t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def pose(self, sim):
        """geometry_msgs/PoseStamped: position (m) and attitude of base_link (FLU) in map (ENU)."""
        return self._t["geometry_msgs/msg/PoseStamped"](header=self._of(sim, "map"), pose=self._of(sim, "pose"))

    def odom(self, sim):
        """nav_msgs/Odometry: the pose in map, the twist in base_link (FLU: velocity m/s, rates
        rad/s), as REP 105 and nav_msgs say. Covariances zero (the truth)."""
        t = self._t
        vel_flu = frames.quat_rotate_inverse(tuple(map(float, sim.quat_wxyz_enu_flu)),
                                             tuple(map(float, sim.vel_enu_mps)))
        return t["nav_msgs/msg/Odometry"](
            header=self._of(sim, "map"), child_frame_id=self.body,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=self._of(sim, "pose"), covariance=self._zero36),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=self._vec(vel_flu), angular=self._vec(sim.rates_radps_flu)),
                covariance=self._zero36))

    def tf(self, sim):
        """tf2_msgs/TFMessage: map -> <name>/base_link."""
        t = self._t
        pose = self._of(sim, "pose")
        p = pose.position
        transform = t["geometry_msgs/msg/Transform"](translation=self._vec((p.x, p.y, p.z)), rotation=pose.orientation)
        return t["tf2_msgs/msg/TFMessage"](transforms=[t["geometry_msgs/msg/TransformStamped"](
            header=self._of(sim, "map"), child_frame_id=self.body, transform=transform)])

    def imu(self, sim, accel_mps2_frd, gyro_radps_frd, accel_var: float, gyro_var: float):
        """sensor_msgs/Imu in base_link (FLU): the models' accelerometer (specific force, m/s^2)
        and gyroscope (rad/s) readings of sitl.sensors (FRD -> FLU), their white-noise variances
        on the diagonals; orientation the true attitude (covariance zero)."""
        import numpy as np

        w, x, y, z = map(float, sim.quat_wxyz_enu_flu)
        return self._t["sensor_msgs/msg/Imu"](
            header=self._of(sim, "body"), orientation=self._quat(w, x, y, z), orientation_covariance=self._zero9,
            angular_velocity=self._vec(frames.frd_to_flu(gyro_radps_frd)),
            angular_velocity_covariance=np.array([gyro_var, 0, 0, 0, gyro_var, 0, 0, 0, gyro_var]),
            linear_acceleration=self._vec(frames.frd_to_flu(accel_mps2_frd)),
            linear_acceleration_covariance=np.array([accel_var, 0, 0, 0, accel_var, 0, 0, 0, accel_var]))

    def navsat(self, t_us: int, fix):
        """sensor_msgs/NavSatFix of a sitl.sensors GpsReading: degrees, altitude m above mean sea
        level (the model's; NavSatFix asks for the WGS 84 ellipsoid: docs/ros2.md), diagonal
        covariance from eph and epv (m^2)."""
        import numpy as np

        t = self._t
        status_t = t["sensor_msgs/msg/NavSatStatus"]
        status = status_t(status=status_t.STATUS_FIX if fix.fix_type >= 3 else status_t.STATUS_NO_FIX,
                          service=status_t.SERVICE_GPS)
        h, v = fix.eph_m ** 2, fix.epv_m ** 2
        fix_t = t["sensor_msgs/msg/NavSatFix"]
        return fix_t(header=self.header(t_us, self.gps), status=status,
                     latitude=fix.lat_deg, longitude=fix.lon_deg, altitude=fix.alt_amsl_m,
                     position_covariance=np.array([h, 0, 0, 0, h, 0, 0, 0, v], dtype=float),
                     position_covariance_type=fix_t.COVARIANCE_TYPE_DIAGONAL_KNOWN)

    def battery(self, sim):
        """sensor_msgs/BatteryState of the battery model (None with it off): terminal voltage V,
        current A (negative: discharging, as BatteryState says), charge and capacity Ah,
        percentage 0..1."""
        pack = sim.battery
        if pack is None:
            return None
        volts, amps, soc = map(float, pack)
        capacity_ah = sim.params.battery.capacity_mah / 1000.0
        b = self._t["sensor_msgs/msg/BatteryState"]
        return b(header=self._of(sim, "body"), voltage=volts, temperature=math.nan, current=-amps,
                 charge=capacity_ah * soc, capacity=capacity_ah, design_capacity=capacity_ah,
                 percentage=min(1.0, max(0.0, soc)), power_supply_status=b.POWER_SUPPLY_STATUS_DISCHARGING,
                 power_supply_health=b.POWER_SUPPLY_HEALTH_GOOD, power_supply_technology=b.POWER_SUPPLY_TECHNOLOGY_LIPO,
                 present=True, cell_voltage=self._none, cell_temperature=self._none, location="", serial_number="")

    def motors(self, sim):
        """sensor_msgs/JointState: one joint per rotor ('rotor_<i>', the frame's numbering),
        velocity its speed (rad/s), effort the voltage applied to its motor (V; docs/ros2.md)."""
        import numpy as np

        speeds = np.asarray(sim.rotor_radps, dtype=float)
        if len(self._rotor_names) != len(speeds):
            self._rotor_names = [f"rotor_{i}" for i in range(len(speeds))]
        return self._t["sensor_msgs/msg/JointState"](
            header=self._of(sim, "body"), name=self._rotor_names, position=self._none, velocity=speeds,
            effort=np.asarray(sim.volts_v, dtype=float))
