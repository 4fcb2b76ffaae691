"""``kite_baselines`` (folder ``baselines/``): direct joint-space BC, kinematic retargeting,
oracle intent. Imported as ``kite_baselines`` so it never shadows OpenAI's ``baselines``.

Empty until the baselines issue lands.
"""
