"""Stand-ins for ``launch`` and ``launch_ros`` (no PyPI wheels), enough to evaluate
``launch/boiler_ctrl.launch.py`` and to start what it describes the way launch_ros would.

What is emulated, from launch_ros (Jazzy): a ``Node`` runs ``EXECUTABLE --ros-args -r __node:=NAME
-r __ns:=NAMESPACE --params-file F ... -r FROM:=TO``, each dict of parameters written to a
temporary params file under the node's fully qualified name, in the order given; a
``ChangeState`` event calls the matched lifecycle node's ``change_state`` service, and an
``OnStateTransition`` handler runs its entities after a transition from its start state to its
goal state. What is not: launch's asyncio event loop, conditions, and every other action.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class Substitution:
    def perform(self, context: LaunchContext) -> str:
        raise NotImplementedError


class LaunchConfiguration(Substitution):
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: LaunchContext) -> str:
        return context.launch_configurations[self.name]


class PathJoinSubstitution(Substitution):
    def __init__(self, parts: list[Any]) -> None:
        self.parts = parts

    def perform(self, context: LaunchContext) -> str:
        return os.path.join(*(perform(p, context) for p in self.parts))


class FindPackageShare(Substitution):
    def __init__(self, package: str) -> None:
        self.package = package

    def perform(self, context: LaunchContext) -> str:
        return str(context.share[self.package])


class PythonExpression(Substitution):
    def __init__(self, parts: list[Any]) -> None:
        self.parts = parts

    def perform(self, context: LaunchContext) -> str:
        return str(eval("".join(perform(p, context) for p in self.parts)))


def perform(value: Any, context: LaunchContext) -> str:
    """A launch value as launch performs it: text as it is, substitutions performed, lists joined."""
    if isinstance(value, Substitution):
        return value.perform(context)
    if isinstance(value, (list, tuple)):
        return "".join(perform(v, context) for v in value)
    return str(value)


@dataclass
class LaunchContext:
    launch_configurations: dict[str, str]
    share: dict[str, Path]


class Action:
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


class DeclareLaunchArgument(Action):
    @property
    def name(self) -> str:
        return str(self.args[0] if self.args else self.kwargs["name"])


class OpaqueFunction(Action):
    pass


class EmitEvent(Action):
    pass


class RegisterEventHandler(Action):
    pass


class LogInfo(Action):
    pass


class Node(Action):
    pass


class LifecycleNode(Node):
    pass


class ChangeState(Action):
    pass


class OnStateTransition(Action):
    pass


def matches_action(action: Action) -> Callable[[Action], bool]:
    matcher = lambda candidate: candidate is action  # noqa: E731
    matcher.target = action  # type: ignore[attr-defined]
    return matcher


class LaunchDescription:
    def __init__(self, entities: list[Any]) -> None:
        self.entities = entities


MODULES = {
    "launch": {"LaunchDescription": LaunchDescription},
    "launch.actions": {
        "DeclareLaunchArgument": DeclareLaunchArgument,
        "OpaqueFunction": OpaqueFunction,
        "EmitEvent": EmitEvent,
        "RegisterEventHandler": RegisterEventHandler,
        "LogInfo": LogInfo,
    },
    "launch.events": {"matches_action": matches_action},
    "launch.substitutions": {
        "LaunchConfiguration": LaunchConfiguration,
        "PathJoinSubstitution": PathJoinSubstitution,
        "PythonExpression": PythonExpression,
    },
    "launch_ros": {},
    "launch_ros.actions": {"Node": Node, "LifecycleNode": LifecycleNode},
    "launch_ros.substitutions": {"FindPackageShare": FindPackageShare},
    "launch_ros.events": {},
    "launch_ros.events.lifecycle": {"ChangeState": ChangeState},
    "launch_ros.event_handlers": {"OnStateTransition": OnStateTransition},
}


def load_launch_file(path: Path, monkeypatch: Any) -> types.ModuleType:
    """Import a launch file with the stand-ins in place of launch and launch_ros."""
    for name, attributes in MODULES.items():
        module = types.ModuleType(name)
        for attribute, value in attributes.items():
            setattr(module, attribute, value)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("boiler_ctrl_launch_under_test", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass
class Launched:
    """What a launch description gave: its declared arguments and the actions it would run."""

    declared: dict[str, DeclareLaunchArgument]
    context: LaunchContext
    actions: list[Action] = field(default_factory=list)

    @property
    def nodes(self) -> dict[str, Node]:
        return {perform(n.kwargs["name"], self.context): n for n in self.actions if isinstance(n, Node)}

    def of(self, kind: type[Action]) -> list[Action]:
        return [a for a in self.actions if isinstance(a, kind)]


def describe(module: types.ModuleType, arguments: dict[str, str], share: dict[str, Path]) -> Launched:
    """``ros2 launch FILE name:=value ...`` up to the point where processes start: the arguments
    (given, else their defaults; a missing one without a default is refused as launch does), and
    every action the description and its opaque functions give."""
    description = module.generate_launch_description()
    declared = {e.name: e for e in description.entities if isinstance(e, DeclareLaunchArgument)}
    unknown = set(arguments) - set(declared)
    assert not unknown, f"not arguments of the launch file: {unknown}"
    context = LaunchContext({}, share)
    for name, argument in declared.items():
        if name in arguments:
            context.launch_configurations[name] = arguments[name]
        elif "default_value" in argument.kwargs:
            context.launch_configurations[name] = perform(argument.kwargs["default_value"], context)
        else:
            raise RuntimeError(f"Included launch description missing required argument '{name}'")
    launched = Launched(declared, context)
    for entity in description.entities:
        if isinstance(entity, OpaqueFunction):
            launched.actions += entity.kwargs["function"](context)
        elif not isinstance(entity, DeclareLaunchArgument):
            launched.actions.append(entity)
    return launched


def command_line(node: Node, context: LaunchContext, bin_dir: Path, scratch: Path) -> list[str]:
    """The command launch_ros runs for ``node``."""
    name, namespace = perform(node.kwargs["name"], context), perform(node.kwargs.get("namespace", ""), context)
    namespace = "/" + namespace.strip("/")
    fqn = f"{namespace.rstrip('/')}/{name}"
    args = [str(bin_dir / perform(node.kwargs["executable"], context)), "--ros-args", "-r", f"__node:={name}"]
    args += ["-r", f"__ns:={namespace}"]
    for i, params in enumerate(node.kwargs.get("parameters", [])):
        if isinstance(params, dict):
            path = scratch / f"launch_params_{name}_{i}.yaml"
            values = {k: perform(v, context) if isinstance(v, Substitution) else v for k, v in params.items()}
            path.write_text(yaml.safe_dump({fqn: {"ros__parameters": values}}))
            args += ["--params-file", str(path)]
        else:
            args += ["--params-file", perform(params, context)]
    for source, target in node.kwargs.get("remappings", []):
        args += ["-r", f"{perform(source, context)}:={perform(target, context)}"]
    return args


def lifecycle_driver(launched: Launched, change_state: Callable[[Node, int], tuple[str, str]]) -> None:
    """Run the lifecycle events as launch_ros would: each ``ChangeState`` emitted calls
    ``change_state(node, transition_id)`` (which returns the transition's start and goal state
    labels), after which each handler registered for that node and those states runs its entities."""
    handlers: list[OnStateTransition] = []
    pending: list[Action] = [a for a in launched.actions if isinstance(a, (EmitEvent, RegisterEventHandler))]
    while pending:
        action = pending.pop(0)
        if isinstance(action, RegisterEventHandler):
            handlers.append(action.args[0] if action.args else action.kwargs["event_handler"])
            continue
        event = action.kwargs["event"]
        node = event.kwargs["lifecycle_node_matcher"].target
        start, goal = change_state(node, event.kwargs["transition_id"])
        for handler in handlers:
            options = handler.kwargs
            states = (options.get("start_state", start), options.get("goal_state", goal))
            if options["target_lifecycle_node"] is node and states == (start, goal):
                pending += options["entities"]
