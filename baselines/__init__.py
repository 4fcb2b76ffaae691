"""``kite_baselines`` (folder ``baselines/``): the baseline zoo.

``joint_bc`` (:mod:`kite_baselines.joint_bc`), ``retarget``
(:mod:`kite_baselines.retarget`), ``physics_retarget``
(:mod:`kite_baselines.physics_retarget`), sharing the BC learner of
:mod:`kite_baselines.bc`; ``kite-baselines train`` (:mod:`kite_baselines.cli`). Imported
as ``kite_baselines`` so it never shadows OpenAI's ``baselines``.
"""
