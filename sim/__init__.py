"""clutterkit.sim: seed 001's target-driven grasping experiment in pybullet.

:mod:`~clutterkit.sim.world` (table, trays, overhead camera, §4.4 scenarios, on
``synth.physics``/``synth.render``), :mod:`~clutterkit.sim.gripper` (floating parallel-jaw
gripper), :mod:`~clutterkit.sim.labels` (antipodal candidates tested by close/lift/shake),
:mod:`~clutterkit.sim.trial` (Algorithms 1–4, Table 4.2 failures), :mod:`~clutterkit.sim.batch`
(parallel, seeded trials), :mod:`~clutterkit.sim.report`, :mod:`~clutterkit.sim.rects` and
:mod:`~clutterkit.sim.dataset` (``clutterkit synth sim``: the sim camera's frames as a
dataset with masks and grasp rectangles, to train the detector and grasper),
:mod:`~clutterkit.sim.grconv` (GR-ConvNet predictions, rectangle-metric scoring and grasper; it
trains through ``clutterkit train grconvnet``), :mod:`~clutterkit.sim.detector` (a Mask R-CNN
training run as the target detector), :mod:`~clutterkit.sim.cli`.
"""
