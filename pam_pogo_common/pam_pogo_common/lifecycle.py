"""Managed (lifecycle) nodes of the workcell, after ros2/demos ``lifecycle_py`` and nav2.

Every node of the graph is a :class:`ManagedNode`. Its parameters are declared in the
constructor (``ros2 param`` answers in every state); the rest follows the ROS 2 lifecycle:

* ``configure``: validate the parameters (a bad one fails the transition, its reason logged),
  build the core objects, create the endpoints (publishers, services, the input
  subscriptions through :meth:`ManagedNode.add_input`).
* ``activate``: succeeds only once every *required* input has a matched publisher and has
  delivered a sample, and every required output (:meth:`ManagedNode.require_output`) has a
  matched subscriber. Requested through the ``change_state`` service the wait is bounded by
  ``activate_timeout_s`` (the executor keeps running meanwhile); on timeout the transition
  fails and the log names each missing stream. An active node runs its input callbacks;
  an inactive one only notes that a sample came and keeps the newest, which is handed to the
  callback on activation (latched state first: transient-local state is delivered once).
* ``deactivate``: the input callbacks stop (nothing is computed or commanded), the node's own
  hook runs (the plant vents, the safety node vents).
* ``cleanup``: every endpoint created in ``configure`` is destroyed, the core objects released.
* ``shutdown``: from any state, deactivate and clean up as needed.

``autostart`` (read-only, default false) makes a node started alone with ``ros2 run`` configure
itself at once (a failure exits with status 2) and then activate as soon as its inputs are
there, retrying every ``activate_timeout_s`` with the missing streams logged. Otherwise the
project's launcher (:mod:`pam_pogo_common.manager`) or ``ros2 lifecycle set`` drives it.

A stop by SIGINT/SIGTERM (the context shut down) runs the deactivate and cleanup hooks from
``destroy_node``, without the state machine (its transition events could not be published any
more): the recorder closes its bag there.

Subclasses implement ``configure_node`` (raise :class:`ValueError`, :class:`KeyError` or a
``pam_pogo_core`` error with the reason), and optionally ``activate_node``,
``deactivate_node``, ``cleanup_node``.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.task import Future

from pam_pogo_common.params import declare

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE

# lifecycle_msgs/Transition ids of the primary transitions, by the label rcl gives them.
_TRANSITION_LABELS = {1: 'configure', 2: 'cleanup', 3: 'activate', 4: 'deactivate',
                      5: 'shutdown', 6: 'shutdown', 7: 'shutdown'}
_POLL_S = 0.01
# Errors that mean "bad configuration": logged with their message only.
_CONFIG_ERRORS = (ValueError, KeyError, OSError, InvalidParameterValueException,
                  InvalidParameterTypeException)


def _is_config_error(exc: BaseException) -> bool:
    return isinstance(exc, _CONFIG_ERRORS) or type(exc).__module__.startswith('pam_pogo_core')


@dataclass
class _Input:
    """A subscription the node needs, and what an inactive node noted of it."""

    topic: str
    subscription: Any
    callback: Callable[[Any], None]
    required: bool
    latched: bool
    heard: bool = False
    newest: Any = None

    def on_inactive(self, msg: Any) -> None:
        self.heard = True
        self.newest = msg


@dataclass
class _Output:
    topic: str
    publisher: Any
    peer: str


class ManagedNode(LifecycleNodeMixin, Node):
    """A lifecycle node with a ready barrier at activation (see the module docstring)."""

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        Node.__init__(self, node_name, **kwargs)
        # The lifecycle services in a reentrant group: an activation that waits for its inputs
        # is a coroutine, and a mutually exclusive group would hold every other callback of
        # the group (the very subscriptions it waits for) until it returns.
        self.lifecycle_group = ReentrantCallbackGroup()
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True,
                                    callback_group=self.lifecycle_group)
        self._service_change_state.callback = self._on_change_state
        self.autostart = bool(declare(
            self, 'autostart', False, 'configure at start-up and activate once every input '
            'is there (a node started alone with ros2 run); false: wait for the lifecycle '
            'manager or `ros2 lifecycle set`', read_only=True))
        self.activate_timeout_s = float(declare(
            self, 'activate_timeout_s', 10.0, 'longest wait of an activate request for every '
            'required input to be matched and heard from [s, wall time]',
            range_=(0.0, 600.0)))
        self.lifecycle_state = 'unconfigured'
        self.active = False
        self._inputs: list[_Input] = []
        self._outputs: list[_Output] = []
        self._created: dict[str, list[Any]] = {}
        self._parameter_callbacks: list[Callable] = []
        self._transition_busy = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

    # -- for subclasses: endpoints of configure ----------------------------------------------
    def add_input(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                  qos: QoSProfile, *, required: bool = True, **kwargs: Any) -> Any:
        """Create a subscription whose ``callback`` runs only while the node is active.

        ``required`` inputs must have a matched publisher and have delivered a sample before
        ``activate`` succeeds. The newest sample received while inactive is passed to
        ``callback`` on activation.
        """
        latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        inp = _Input(topic, None, callback, required, latched)
        inp.subscription = self.create_subscription(msg_type, topic, inp.on_inactive, qos,
                                                    **kwargs)
        if self.active:
            inp.subscription.callback = callback
        self._inputs.append(inp)
        return inp.subscription

    def require_output(self, publisher: Any, peer: str) -> None:
        """``activate`` also waits for ``publisher`` to be matched by a subscriber (``peer``
        names who that should be, for the error message)."""
        self._outputs.append(_Output(publisher.topic_name, publisher, peer))

    def on_set_parameters(self, callback: Callable) -> None:
        """Register a set-parameters callback that lives until cleanup."""
        self.add_on_set_parameters_callback(callback)
        self._parameter_callbacks.append(callback)

    def heard(self, topic: str) -> bool:
        """Whether the input on ``topic`` delivered a sample since configure."""
        return any(i.heard for i in self._inputs if i.topic == topic)

    def missing_streams(self) -> list[str]:
        """What activation still waits for, one phrase per stream ([] when ready)."""
        out = []
        for inp in self._inputs:
            if not inp.required:
                continue
            if inp.subscription.get_publisher_count() == 0:
                out.append(f'{inp.topic}: no publisher matched')
            elif not inp.heard:
                out.append(f'{inp.topic}: publisher matched, no sample received yet')
        for o in self._outputs:
            if o.publisher.get_subscription_count() == 0:
                out.append(f'{o.topic}: no subscriber matched ({o.peer})')
        return out

    # -- hooks --------------------------------------------------------------------------------
    def configure_node(self) -> None:
        """Validate parameters, build core objects, create endpoints (raise with a reason)."""

    def activate_node(self) -> None:
        """Start commanding/publishing (inputs are already flowing)."""

    def deactivate_node(self) -> None:
        """Stop: the input callbacks no longer run after this."""

    def cleanup_node(self) -> None:
        """Release what configure built (its endpoints are destroyed after this)."""

    # -- lifecycle callbacks ------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        before = self._entities()
        try:
            self.configure_node()
        except Exception as exc:  # noqa: BLE001 - every failure is reported, none escapes
            self._log_failure('configure', exc)
            self._created = self._new_entities(before)
            self._release()
            return FAILURE
        self._created = self._new_entities(before)
        self.lifecycle_state = 'inactive'
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        missing = self.missing_streams()
        if missing:
            self.get_logger().error('activate failed, inputs not ready: ' + '; '.join(missing))
            return FAILURE
        self.active = True
        try:
            self.activate_node()
        except Exception as exc:  # noqa: BLE001
            self.active = False
            self._log_failure('activate', exc)
            return FAILURE
        for inp in self._inputs:
            inp.subscription.callback = inp.callback
        # The newest sample of each input heard while inactive is handled now: latched state
        # first (it is delivered once), then the streams, in the order they were added. In
        # lockstep that is the very sample the plant waits on (it re-publishes step k until
        # the loop closes), so each node answers it at once and the bring-up does not wait for
        # the next re-publish at every stage.
        for inp in sorted(self._inputs, key=lambda i: not i.latched):
            if inp.newest is not None:
                msg, inp.newest = inp.newest, None
                inp.callback(msg)
        self.lifecycle_state = 'active'
        self.get_logger().info('active')
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        self.get_logger().info('inactive')
        return SUCCESS

    def _deactivate(self) -> None:
        """Inputs stopped, the node's own deactivation (a failure logged: deactivating cannot
        be refused), inactive."""
        self._stop_inputs()
        try:
            self.deactivate_node()
        except Exception as exc:  # noqa: BLE001
            self._log_failure('deactivate', exc)
        self.lifecycle_state = 'inactive'

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._run_cleanup()
        self.lifecycle_state = 'unconfigured'
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_all()
        self.lifecycle_state = 'finalized'
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f'error in a transition from {state.label}: cleaning up')
        self._stop_all()
        self.lifecycle_state = 'unconfigured'
        return SUCCESS

    def destroy_node(self) -> None:
        """SIGINT/SIGTERM or the end of main: the node's own deactivate and cleanup first."""
        try:
            self._stop_all(release=False)     # Node.destroy_node destroys every endpoint
        finally:
            Node.destroy_node(self)

    # -- the change_state service, with a waiting activation ----------------------------------
    async def _on_change_state(self, request: Any, response: Any) -> Any:
        label = request.transition.label or _TRANSITION_LABELS.get(request.transition.id, '')
        if self._transition_busy:
            self.get_logger().warning(f'{label or request.transition.id}: refused, another '
                                      'transition is in progress')
            response.success = False
            return response
        self._transition_busy = True
        try:
            if label == 'activate' and self.lifecycle_state == 'inactive':
                await self.wait_for_inputs(self.activate_timeout_s)
            response.success = self.trigger(label) == SUCCESS
        finally:
            self._transition_busy = False
        return response

    def trigger(self, label: str) -> TransitionCallbackReturn:
        """Run the primary transition ``label`` now (FAILURE, logged, if not valid here)."""
        triggers = {'configure': self.trigger_configure, 'cleanup': self.trigger_cleanup,
                    'activate': self.trigger_activate, 'deactivate': self.trigger_deactivate,
                    'shutdown': self.trigger_shutdown}
        fn = triggers.get(label)
        if fn is None:
            self.get_logger().error(f'unknown transition {label!r}; one of {", ".join(triggers)}')
            return FAILURE
        try:
            return fn()
        except _rclpy.RCLError:
            self.get_logger().error(f'transition {label} is not possible from state '
                                    f'{self.lifecycle_state}')
            return FAILURE

    async def wait_for_inputs(self, timeout_s: float) -> list[str]:
        """Wait (without blocking the executor) until nothing is missing or ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        missing = self.missing_streams()
        if not missing:
            return missing
        tick: list[Future] = [Future()]

        def on_tick() -> None:
            if not tick[0].done():
                tick[0].set_result(None)
        timer = self.create_timer(_POLL_S, on_tick, callback_group=self.lifecycle_group,
                                  clock=self._steady)
        try:
            while missing and time.monotonic() < deadline:
                await tick[0]
                tick[0] = Future()
                missing = self.missing_streams()
        finally:
            self.destroy_timer(timer)
        return missing

    async def autostart_activate(self) -> None:
        """``autostart``: activate once the inputs are there, retrying until it succeeds."""
        while self.lifecycle_state == 'inactive' and self.context.ok():
            missing = await self.wait_for_inputs(max(self.activate_timeout_s, 0.1))
            if not missing:
                if self.trigger('activate') == SUCCESS:
                    return
            else:
                self.get_logger().warning('autostart: still waiting for ' + '; '.join(missing))

    # -- internals ----------------------------------------------------------------------------
    def _log_failure(self, transition: str, exc: BaseException) -> None:
        if _is_config_error(exc):
            self.get_logger().error(f'{transition} failed: {exc}')
        else:
            self.get_logger().error(f'{transition} failed: {exc!r}\n{traceback.format_exc()}')

    def _stop_inputs(self) -> None:
        self.active = False
        for inp in self._inputs:
            inp.subscription.callback = inp.on_inactive

    def _run_cleanup(self, release: bool = True) -> None:
        try:
            self.cleanup_node()
        except Exception as exc:  # noqa: BLE001
            self._log_failure('cleanup', exc)
        if release:
            self._release()

    def _stop_all(self, release: bool = True) -> None:
        if self.lifecycle_state == 'active':
            self._deactivate()
        if self.lifecycle_state == 'inactive':
            self._run_cleanup(release)
            self.lifecycle_state = 'unconfigured'

    def _entities(self) -> dict[str, set[int]]:
        return {kind: {id(e) for e in getattr(self, kind)}
                for kind in ('publishers', 'subscriptions', 'services', 'clients', 'timers')}

    def _new_entities(self, before: dict[str, set[int]]) -> dict[str, list[Any]]:
        return {kind: [e for e in getattr(self, kind) if id(e) not in before[kind]]
                for kind in before}

    def _release(self) -> None:
        destroy = {'publishers': self.destroy_publisher,
                   'subscriptions': self.destroy_subscription,
                   'services': self.destroy_service, 'clients': self.destroy_client,
                   'timers': self.destroy_timer}
        for kind, entities in self._created.items():
            for e in entities:
                destroy[kind](e)
        self._created = {}
        for cb in self._parameter_callbacks:
            self.remove_on_set_parameters_callback(cb)
        self._parameter_callbacks.clear()
        self._inputs.clear()
        self._outputs.clear()
        self.active = False
