"""The moving support (docs/model.md §12): capsule ``support_capsule`` of ``contact.capsules``
follows the ``~/support_pose`` topic.

A mixin of :class:`morphorod_ros.shoot_node.ShootNode`. The callback only checks the message and
keeps the newest pose; the physics worker moves the capsule through
``Shoot.update_params(**{"contact.capsules": ...})``, the one validation path of every parameter
(the core refuses a capsule that would be inside the stem), and the executor then adopts the
accepted obstacles as the ``contact.capsules`` parameter, so ``ros2 param get`` tells the truth.
A stream of poses while the worker is busy costs one move, to the newest pose.
"""

from __future__ import annotations

import threading
from typing import Any

from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.task import Future

from . import contact_conversions as cc
from .sim_loop import SimulationLoop


class SupportFollowing:
    """``~/support_pose`` → the support capsule (a mixin: it uses the node's worker)."""

    def _start_support(self, values: dict[str, Any]) -> None:
        """State of the moving support; ``ValueError`` if ``support_capsule`` names no capsule."""
        self._support_index = int(values["support_capsule"])
        if self._support_index >= 0:
            try:
                cc.moved_capsules(values["contact.capsules"], self._support_index,
                                  (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            except cc.SupportRejected as exc:
                raise ValueError(f"parameter 'support_capsule': {exc}") from None
        self._support_lock = threading.Lock()
        self._support_target: tuple | None = None  # the newest pose not yet applied
        self._support_messages = 0  # support_pose received
        self._support_rejections = 0  # support_pose refused (the message or the move)
        self._support_refusing = False  # the last pose was refused (and that was logged)
        self._support_moved = False  # a pose moved the support once (logged once)

    def _create_support_interfaces(self) -> None:
        self.create_subscription(PoseStamped, "~/support_pose",
                                 self._contained(self._on_support_pose), 10)

    def _on_support_pose(self, msg: PoseStamped) -> None:
        """Keep the newest pose and have the worker move the support to it."""
        self._support_messages += 1
        try:
            if self._support_index < 0:
                raise cc.SupportRejected("support_capsule is -1: no capsule follows "
                                         "support_pose (set support_capsule to its index in "
                                         "contact.capsules)")
            target = (*cc.support_pose_from_msg(msg, self._frame_id), self._support_index)
        except cc.SupportRejected as exc:
            self._support_refused(str(exc))
            return
        with self._support_lock:
            pending = self._support_target is not None
            self._support_target = target
        if pending:  # the command already posted will take this pose
            return
        future = Future(executor=self.executor)
        future.add_done_callback(self._contained(self._support_done))  # runs on the executor

        def move(loop: SimulationLoop) -> None:
            with self._support_lock:
                (position, quaternion, index), self._support_target = self._support_target, None
            try:
                new = cc.moved_capsules(loop.shoot.params["contact.capsules"], index, position,
                                        quaternion)
                loop.shoot.update_params(**{"contact.capsules": new})
            except ValueError as exc:  # SupportRejected or the core's refusal
                outcome = (None, str(exc))
            else:
                loop.changed()
                outcome = (new, None)
            if not self._closed:
                future.set_result(outcome)

        self._loop.post(move)

    def _support_done(self, future: Future) -> None:
        """On the executor: adopt the moved obstacles as the parameter, or log the refusal."""
        new, reason = future.result()
        if new is None:
            self._support_refused(f"{reason}; the obstacle stays where it was")
            return
        self._adopting = True  # the shoot has these values already
        try:
            result = self.set_parameters([Parameter("contact.capsules", value=list(new))])[0]
        finally:
            self._adopting = False
        if not result.successful:  # cannot happen: the core accepted the same value
            self.get_logger().error(f"contact.capsules not updated after the support moved: "
                                    f"{result.reason}")
        self._support_refusing = False
        if not self._support_moved:
            self._support_moved = True
            a, b = new[7 * self._support_index:7 * self._support_index + 3], \
                new[7 * self._support_index + 3:7 * self._support_index + 6]
            self.get_logger().info(
                f"capsule {self._support_index} follows support_pose from t = "
                f"{self._loop.stable.t:g} s: now from ({a[0]:.3f}, {a[1]:.3f}, {a[2]:.3f}) to "
                f"({b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}) m")

    def _support_refused(self, reason: str) -> None:
        """Count a refusal; log the first of a run of refusals (a stream of bad poses is one
        line; the diagnostics count them all)."""
        self._support_rejections += 1
        if not self._support_refusing:
            self._support_refusing = True
            self.get_logger().warn(f"support_pose refused: {reason} (further refusals are "
                                   "counted in the diagnostics until a pose is accepted)")
