"""The ``managed_localizer`` node: the localizer as a lifecycle node, for Nav2's lifecycle manager.

configure reads the parameters, loads the model and opens the topics; activate
starts answering frames (and activates the publishers); deactivate stops
answering; cleanup closes the topics and releases the model. A configure that
fails (bad parameter, unusable model) logs why and leaves the node
unconfigured, so the manager can report it and try again.
"""
from __future__ import annotations

from typing import Any, List, Optional

from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn

from .localizer import LocalizerLogic, run_node
from .localizer_parameters import StartupError, declare_parameters, read_settings

NODE_NAME = "managed_localizer"


class ManagedLocalizer(LifecycleNode):
    """E-PoseNet relocalization as a managed node: frames are localized only while active."""

    def __init__(self, **kwargs: Any):
        super().__init__(NODE_NAME, **kwargs)
        declare_parameters(self)
        self.logic: Optional[LocalizerLogic] = None  # from configure to cleanup

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            self.logic = LocalizerLogic(self, read_settings(self), self.create_lifecycle_publisher,
                                        self.destroy_lifecycle_publisher, accepting=False)
        except Exception as exc:  # noqa: BLE001 - a bad topic name from rclpy too: report, keep nothing, stay put
            reason = exc if isinstance(exc, StartupError) else f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"configure failed: {reason}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        # publishers up first and frames answered after, so no pose or seed meets a publisher still down
        result = super().on_activate(state)
        if result == TransitionCallbackReturn.SUCCESS:
            self.logic.set_accepting(True)
        return result

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self.logic.set_accepting(False)  # waits for a frame being published, then the publishers go down
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        if self.logic is not None:
            self.logic.close()
            self.logic = None

    def close(self) -> None:
        """Release what configure opened and destroy the node."""
        self._release()
        self.destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run eposenet_ros managed_localizer`` (starts unconfigured)."""
    return run_node(ManagedLocalizer, NODE_NAME, args, managed=" (managed: drive it with lifecycle transitions)")
