"""KITE agents: the agent interface and registry, the built-in agents, the evaluation
harness (``kite-eval``, :mod:`kite_agents.evaluation`) and the KITE method itself: the
contact encoder, the per-embodiment decoders trained from kinematics alone, the intent
policy, the intent-space wrappers and the ``kite``, ``kite-paper`` and ``oracle`` agents
(``kite-train``; see ``docs/kite.md``).

It depends on ``kite_envs``, never the reverse.
"""

from kite_agents.interface import (ENTRY_POINT_GROUP, Agent, MissingCheckpointError, agent_factory, agent_names,
                                   agent_options, make_agent, register_agent)

__all__ = ["Agent", "ENTRY_POINT_GROUP", "MissingCheckpointError", "agent_factory", "agent_names", "agent_options",
           "make_agent", "register_agent"]
