"""clutterkit.sim: seed 001's target-driven grasping experiment in pybullet.

:mod:`~clutterkit.sim.trial` (Algorithms 1–4, Table 4.2 failures), :mod:`~clutterkit.sim.batch`
(parallel, seeded trials), :mod:`~clutterkit.sim.report`, :mod:`~clutterkit.sim.detector` (a
Mask R-CNN training run as the target detector), :mod:`~clutterkit.sim.cli`. The pieces it
stands on live lower in the stack, so ``synth`` and ``train`` need nothing from here: the
grasping world, gripper, grasp labels and the ``synth sim`` frames in ``synth``
(:mod:`~clutterkit.synth.grasp_world`, :mod:`~clutterkit.synth.gripper`,
:mod:`~clutterkit.synth.grasp_labels`, :mod:`~clutterkit.synth.sim_frames`), the rectangle
geometry in :mod:`~clutterkit.grasp.rects`, and GR-ConvNet's prediction, scoring and grasper
in :mod:`~clutterkit.train.grconv`.
"""
