"""The agent interface every method of the suite honours, and the registry that finds them.

An agent is made for one environment and then plays any number of its episodes::

    env = gym.make("KITE/KeyboardPress-AllegroHand-v0")
    agent = make_agent("expert", env, source="WujiHand")
    obs, info = env.reset(seed=10_000_000)
    agent.reset(10_000_000)                   # always right after env.reset, same seed
    obs, reward, terminated, truncated, info = env.step(agent.act(obs))

``act`` returns absolute joint targets, shape ``env.action_space.shape``, in the order of
``env.unwrapped.embodiment.joint_names`` (m for slides, rad for hinges).

Names are looked up case-insensitively in this order:

1. the built-ins ``expert`` (the privileged scripted expert), ``random`` (uniform joint
   targets, seeded by the episode seed), ``kite`` and ``kite-paper`` (the KITE agent, with
   and without the decoder's FK refinement) and ``oracle`` (the true intent of a replayed
   source expert through the target's decoder; privileged);
2. names added in this process with :func:`register_agent` (not seen by worker processes:
   use 3 or 4 for anything ``kite-eval --workers N`` should find);
3. the entry-point group ``kite_agents.agents`` of installed packages, e.g. in a
   package's ``pyproject.toml``::

       [project.entry-points."kite_agents.agents"]
       my_agent = "my_package.agent:make"     # make(env, *, source=None, **options) -> Agent

4. a ``"package.module:attribute"`` path to such a factory (imported on use).

A factory is any callable ``factory(env, *, source=None, **options)`` returning an object
with the :class:`Agent` attributes; a class whose ``__init__`` has that signature is one.
"""

from __future__ import annotations

import importlib
import inspect
from importlib import metadata
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

ENTRY_POINT_GROUP = "kite_agents.agents"

_BUILTIN: dict[str, str] = {
    "expert": "kite_agents.builtin:ExpertAgent",
    "random": "kite_agents.builtin:RandomAgent",
    "kite": "kite_agents.kite:KiteAgent",
    "kite-paper": "kite_agents.kite:make_kite_paper",
    "oracle": "kite_agents.oracle:OracleAgent",
    "kite-nolatent": "kite_agents.no_latent:NoLatentAgent",
}
_REGISTERED: dict[str, Callable[..., "Agent"]] = {}


@runtime_checkable
class Agent(Protocol):
    """What the evaluation harness needs from an agent.

    Attributes:
        name: registry name (``"expert"``, ``"random"``, ``"kite"``...).
        version: the agent's code version, recorded in results files.
        checkpoint: sha256 (hex) of the weights file it loaded, or ``None`` without weights.
        privileged: ``True`` if it reads simulator state beyond the observation (the
            scripted expert, an oracle); results and the leaderboard mark such agents.
            A non-privileged agent uses only the observations passed to :meth:`act`
            (and the env's spaces and embodiment description given at construction).
    """

    name: str
    version: str
    checkpoint: str | None
    privileged: bool

    def reset(self, seed: int) -> None:
        """Start an episode; called right after ``env.reset(seed=seed)`` with the same seed.
        Any randomness of the agent must come from ``seed``, so episodes are reproducible."""

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """Joint targets (n,) for the current step, from the env's observation dict."""


class MissingCheckpointError(LookupError):
    """An agent has no trained weights for the requested source embodiment or task.

    The message names what is missing, where it was looked for, and the command that
    trains it, e.g. ``kite-train --task CubePick --source Gripper``.
    """

    def __init__(self, agent: str, source: str | None, task: str, looked_in: str, train_command: str) -> None:
        super().__init__(f"agent {agent!r} has no checkpoint for source {source!r} on task {task!r} "
                         f"(looked in {looked_in}); train one with: {train_command}")
        self.agent, self.source, self.task = agent, source, task
        self.train_command = train_command


def register_agent(name: str, factory: Callable[..., Agent]) -> None:
    """Make ``factory`` available as ``name`` in this process (see the module docstring
    for agents that worker processes must find too)."""
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"agent names are letters, digits, '-' and '_'; got {name!r}")
    _REGISTERED[name.lower()] = factory


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name.lower(): ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def agent_names() -> tuple[str, ...]:
    """Every agent name this process can make: built-ins, registered, installed entry points."""
    names = list(_BUILTIN)
    for name in [*_REGISTERED, *_entry_points()]:
        if name not in names:
            names.append(name)
    return tuple(names)


def _import_path(path: str) -> Any:
    module_name, _, attribute = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"agent {path!r}: cannot import module {module_name!r} ({err})") from err
    try:
        obj: Any = module
        for part in attribute.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ValueError(f"agent {path!r}: module {module_name!r} has no attribute {attribute!r}") from None
    return obj


def agent_factory(name: str) -> Callable[..., Agent]:
    """The factory behind ``name`` (see the module docstring for the lookup order).

    Raises:
        ValueError: unknown name; the message lists the valid ones.
    """
    key = name.lower()
    if key in _BUILTIN:
        return _import_path(_BUILTIN[key])
    if key in _REGISTERED:
        return _REGISTERED[key]
    entry = _entry_points().get(key)
    if entry is not None:
        return entry.load()
    if ":" in name:
        return _import_path(name)
    raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(agent_names())} "
                     "(or a 'package.module:factory' path)")


def agent_options(name: str) -> dict[str, Any]:
    """The keyword options ``name``'s factory takes, with their defaults
    (``inspect.Parameter.empty`` for required ones); ``env`` and ``source`` excluded."""
    signature = inspect.signature(agent_factory(name))
    return {p.name: p.default for p in signature.parameters.values()
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and p.name not in ("env", "source", "self")}


def _accepts_any_keyword(factory: Callable[..., Any]) -> bool:
    return any(p.kind is p.VAR_KEYWORD for p in inspect.signature(factory).parameters.values())


def make_agent(name: str, env: Any, *, source: str | None = None, **options: Any) -> Agent:
    """An agent for ``env`` (a ``KITE/...`` env, wrapped or not).

    Args:
        name: registry name (case-insensitive) or ``"package.module:factory"``.
        env: the environment it will act in; its embodiment is the *target*.
        source: the embodiment whose demonstrations or checkpoint the agent was trained
            on (canonical name, e.g. ``"Gripper"``); ``None`` for agents that need none.
        **options: the agent's own keyword options (``kite-eval --agent-opt key=value``).

    Raises:
        ValueError: unknown agent (lists the valid ones) or an option it does not take
            (lists the ones it does).
        MissingCheckpointError: no trained weights for ``source``; names the training command.
    """
    factory = agent_factory(name)
    if not _accepts_any_keyword(factory):
        valid = agent_options(name)
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ValueError(f"agent {name!r} does not take option(s) {', '.join(unknown)}; "
                             f"its options: {', '.join(valid) or 'none'}")
    agent = factory(env, source=source, **options)
    missing = [a for a in ("name", "version", "checkpoint", "privileged", "reset", "act") if not hasattr(agent, a)]
    if missing:
        raise TypeError(f"agent {name!r} ({type(agent).__name__}) lacks {', '.join(missing)} of the Agent interface")
    return agent
