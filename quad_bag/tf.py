"""``/tf`` (``world -> base_link``) derived from ``/quad/state``, as ``tf2_msgs/msg/TFMessage`` CDR.

Why derived, and here: the ROS 2 Jazzy wheels on PyPI ship no ``tf2_msgs``, so on a machine
without a sourced Jazzy no node can import the type to publish ``/tf``. Generating its Python
type support at install time was rejected: it needs ``ament_cmake`` (not among the wheels), a C
compiler and CMake on every user's machine, and a build step inside ``pip install``. The
transform is fully determined by each state (``nav_msgs/Odometry``: pose of ``child_frame_id``
in ``header.frame_id``, REP 105), so the recorder and the live bridge build the TFMessage
bytes from the state bytes with rosbags' CDR serializer, which knows every Jazzy type. The
bytes are what ``tf2_ros`` would put on the wire: ``ros2 bag play`` of a quad bag feeds RViz,
and Foxglove's 3D panel reads them from a bag, a replay or the live bridge alike.

Pure: bytes in, bytes out; no rclpy.
"""

from __future__ import annotations

from functools import cache
from typing import Any, Final

import numpy as np

from quad_bag.layout import BagError
from quad_bag.qos import OfferedQos, offered_qos

__all__ = [
    "TF_MSGTYPE",
    "TF_OFFERED_QOS",
    "TF_TOPIC",
    "tf_from_state_cdr",
    "tf_message_definition",
    "tf_type_hash",
    "warm_up",
]

TF_TOPIC: Final = "/tf"
TF_MSGTYPE: Final = "tf2_msgs/msg/TFMessage"
STATE_MSGTYPE: Final = "nav_msgs/msg/Odometry"
#: What tf2_ros' TransformBroadcaster offers (``DynamicBroadcasterQoS``: reliable, volatile,
#: keep last 100), recorded so that a replay re-offers it.
TF_OFFERED_QOS: Final[OfferedQos] = offered_qos(
    history="keep_last", depth=100, reliability="reliable", durability="volatile"
)


@cache
def _typestore() -> Any:
    # rosbags is imported here, not at module import: `quad_bag` stays importable (and the
    # CLI fast) where only the bag reader is needed
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@cache
def tf_message_definition() -> str:
    """Full ``ros2msg`` text of TFMessage with its nested types (rosbags' generator)."""
    text, _ = _typestore().generate_msgdef(TF_MSGTYPE, ros_version=2)
    return str(text)


@cache
def tf_type_hash() -> str:
    """RIHS01 type hash of TFMessage (rosbags computes it as rosidl does)."""
    return str(_typestore().hash_rihs01(TF_MSGTYPE))


def tf_from_state_cdr(state_cdr: bytes | memoryview) -> bytes:
    """The ``/tf`` message of one ``/quad/state``: one TransformStamped, same stamp and frames.

    The state's header (sim-time stamp, ``frame_id`` = world) becomes the transform's header,
    its ``child_frame_id`` (base_link) the child frame, its pose the translation and rotation.
    A payload that is not an Odometry raises :class:`BagError`.
    """
    store = _typestore()
    try:
        odom = store.deserialize_cdr(bytes(state_cdr), STATE_MSGTYPE)
    except Exception as exc:  # rosbags raises several kinds for a malformed payload
        raise BagError(f"/tf from state: expected a CDR {STATE_MSGTYPE}, got {exc}") from exc
    types = store.types
    pose = odom.pose.pose
    transform = types["geometry_msgs/msg/TransformStamped"](
        header=odom.header,
        child_frame_id=odom.child_frame_id,
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](
                x=pose.position.x, y=pose.position.y, z=pose.position.z
            ),
            rotation=pose.orientation,
        ),
    )
    message = types[TF_MSGTYPE](transforms=[transform])
    return bytes(store.serialize_cdr(message, TF_MSGTYPE))


def warm_up() -> None:
    """Build the type store and rosbags' generated (de)serializers now, not at the first state.

    The first conversion costs a few hundred milliseconds (the Jazzy type store, code
    generation); a node calls this while starting, so a flight's first states do not wait.
    """
    types = _typestore().types
    vec = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    cov = np.zeros(36)
    state = types[STATE_MSGTYPE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="world"
        ),
        child_frame_id="base_link",
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=cov,
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=vec, angular=vec), covariance=cov
        ),
    )
    tf_from_state_cdr(_typestore().serialize_cdr(state, STATE_MSGTYPE))
    tf_message_definition()
    tf_type_hash()
