"""The models ``clutterkit train`` knows, by name: one torch-free table, so the CLI lists them
(``clutterkit --help``, ``train --help``) without importing torch, and
:data:`clutterkit.train.models.MODELS` is built from the same names (it refuses to import when
a name has no module or a module no name)."""

from __future__ import annotations

MODEL_TABLE: dict[str, tuple[str, str]] = {
    "maskrcnn": ("segmentation",
                 "Mask R-CNN (torchvision): resnet50/18/101 or mobilenet_v3_large FPN."),
    "yolact": ("segmentation", "YOLACT++ (seed 000)."),
    "adaptis": ("segmentation", "AdaptIS-like point-proposal network (seed 002)."),
    "grconvnet": ("grasp", "GR-ConvNet (Kumra et al. 2020) on the annotations' simulated grasps "
                  "(synth ycb --set grasps.enabled=true); validated with the rectangle metric."),
}
"""Model name → (task, one-line help). Task ``segmentation`` trains on COCO samples and
validates with mask AP; ``grasp`` on dense grasp maps, validated with the rectangle metric."""

MODEL_HELP: dict[str, str] = {name: text for name, (_task, text) in MODEL_TABLE.items()}
"""Model name → its ``clutterkit train <model>`` help line."""
GRASP_MODELS: tuple[str, ...] = tuple(n for n, (task, _) in MODEL_TABLE.items() if task == "grasp")
"""Models of task ``grasp``."""
