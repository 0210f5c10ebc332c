# YOLACT++ small enough for a CPU: ResNet-18, 128-channel FPN, k = 16 prototypes, 320²,
# anchors 14/28/56/112/224 × 3 scales × 3 ratios (shared/notes/models.md §1, "Smallest honest
# CPU configuration": ~0.23 s per training image and ~80 ms per inference at 320 px on a
# 2-core CPU; 300 images ≈ 70 s per epoch).
#   clutterkit train yolact --config configs/train/yolact_tiny.yaml --data D --out R
# 1000 steps × batch 4 ≈ 13 epochs of 300 images. From random weights (the default: nothing
# is downloaded) SGD at lr 0.01 (10× the paper's, which starts from ImageNet weights) trains
# the masks within tens of steps on tiny sets (tests/train/test_yolact.py); AdamW at 1e-3
# without warm-up let the ReLU prototypes die early in our runs. With
# --set model.backbone_weights=IMAGENET1K_V1 the backbone BN is frozen (freeze_bn null = auto)
# and the paper's lr 0.001 is the safer start.
# No DCN in this CPU preset: torchvision's deform_conv2d CPU kernel made a training step take
# 5–15 s (issue 15); the paper preset configs/train/yolact_plus_r50.yaml keeps DCN on, and
# --set model.dcn=true brings it back here (benchmarks/infer_fps.py prints its cost).
optimizer: sgd
lr: 0.01
momentum: 0.9
weight_decay: 0.0005
warmup_steps: 100
warmup_factor: 0.001
schedule: multistep
milestones: [0.75, 0.9]
gamma: 0.1
clip_grad_norm: 10.0
batch_size: 4
max_steps: 1000
input_size: 320
augment: flip
val_every: 200
ckpt_every: 200
model:
  backbone: resnet18
  backbone_weights: null
  freeze_bn: null
  fpn_channels: 128
  num_prototypes: 16
  input_size: 320
  anchor_sizes: [14, 28, 56, 112, 224]
  dcn: false                # YOLACT++'s DCNv2 off on CPU (see above)
  rescoring: true
