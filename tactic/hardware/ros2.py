"""Optional ROS 2 bridge of the skin driver (topics + a tare service), as the paper's driver
exposes them. Used only where ``rclpy`` imports; nothing else in ``tactic`` needs ROS.

- ``<ns>/forces`` (``std_msgs/Float32MultiArray``): the (N_s,) taxel forces, N, per frame;
- ``<ns>/status`` (``std_msgs/String``): JSON ``{"ok", "faults": [...], "valid": [...]}``;
- ``<ns>/tare`` (``std_srvs/Trigger``): tare now; ``success`` when every channel was
  accepted, ``message`` naming the rejected ones.

Run it with ``tactic skin listen --ros2`` (the driver's other options apply).
"""

from __future__ import annotations

import json

ROS2_HELP = (
    "the ROS 2 bridge needs rclpy, std_msgs and std_srvs (a sourced ROS 2 "
    "installation, e.g. `source /opt/ros/humble/setup.bash`)"
)


def ros2_available() -> bool:
    """Whether ``rclpy`` can be imported here."""
    import importlib.util

    return importlib.util.find_spec("rclpy") is not None


class SkinRos2Bridge:
    """Publishes a started :class:`~tactic.hardware.SkinDriver`'s frames and serves tares.

    Args:
        driver: the skin driver (frames are published from its publish thread).
        namespace: topic prefix.

    Raises:
        ImportError: ``rclpy`` or the message packages are missing (:data:`ROS2_HELP`).
    """

    def __init__(self, driver, namespace: str = "/skin") -> None:
        try:
            import rclpy
            from std_msgs.msg import Float32MultiArray, String
            from std_srvs.srv import Trigger
        except ImportError as e:
            raise ImportError(ROS2_HELP) from e
        self._rclpy, self._Float, self._String = rclpy, Float32MultiArray, String
        if not rclpy.ok():
            rclpy.init()
        self.driver = driver
        self.node = rclpy.create_node("skin_driver")
        ns = namespace.rstrip("/")
        self._forces = self.node.create_publisher(Float32MultiArray, f"{ns}/forces", 10)
        self._status = self.node.create_publisher(String, f"{ns}/status", 10)
        self.node.create_service(Trigger, f"{ns}/tare", self._tare)
        driver.subscribe(self._publish)

    def _publish(self, frame) -> None:
        msg = self._Float()
        msg.data = [float(x) for x in frame.forces]
        self._forces.publish(msg)
        st = self._String()
        st.data = json.dumps(
            {
                "ok": frame.status.ok,
                "faults": [str(f) for f in frame.status.faults],
                "valid": frame.status.valid.tolist(),
            }
        )
        self._status.publish(st)

    def _tare(self, request, response):
        res = self.driver.tare()
        rejected = [
            f"board {b} channel {c}"
            for b, r in res.items()
            for c in range(len(r.accepted))
            if not r.accepted[c] and self.driver.wiring.taxels_of(b)[c] >= 0
        ]
        response.success = not rejected
        response.message = "tared" if not rejected else "rejected: " + ", ".join(rejected)
        return response

    def spin(self) -> None:
        """Serve the tare service until interrupted (the topics publish from the driver)."""
        try:
            self._rclpy.spin(self.node)
        finally:
            self.node.destroy_node()


__all__ = ["ROS2_HELP", "SkinRos2Bridge", "ros2_available"]
