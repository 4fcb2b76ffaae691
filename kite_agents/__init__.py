"""KITE agents: the latent-intent policy and the per-embodiment action decoders.

Empty until the agent issue lands; it will depend on ``kite_envs`` (embodiment
kinematics for the decoders' synthetic data), never the reverse.
"""
