# AdaptIS-like model on a ResNet-50 FPN (stride-4 features), the plant seed's setting.
# Seed 002 (002_5fee67a01e17e683.txt) §4.1: 640 px input ("the optimal input size of the
# network in inference was 640 pixels"), two-stage training (230 epochs backbone + heads,
# then 15 epochs of the proposal head alone). Optimiser: Adam 5e-4 with cosine decay
# (AdaptIS Toy/Cityscapes stage 2, notes/models.md §2); 6 points per image (Cityscapes).
#
# Stage 1:  clutterkit train adaptis --data D --out R1 --config configs/train/adaptis_r50.yaml
# Stage 2:  clutterkit train adaptis --data D --out R2 --config configs/train/adaptis_r50.yaml \
#             --weights R1/checkpoints/last.pt --set model.stage=proposals --set max_steps=10000
# (stage 2 is ~15/230 of stage 1; it starts a new run from stage 1's weights.)
optimizer: adamw
lr: 0.0005
weight_decay: 0.0001
schedule: cosine
warmup_steps: 500
batch_size: 8
max_steps: 150000        # ≈ 230 epochs of the seed's 5500 training images at batch 8
val_every: 5000
ckpt_every: 5000
input_size: 640
model:
  backbone: resnet50               # ResNet-50 + FPN, stride-4 features (model.backbone_weights=IMAGENET1K_V1 to start from ImageNet)
  feature_channels: 64
  head_channels: 32
  points_per_image: 6              # Cityscapes (MXNet) setting
  proposal_points_per_object: 48   # Cityscapes stage 2
  norm_radius: 210.0               # Toy's 42 px at 128 px, scaled to 640 px
  mask_focal_alpha: 0.25           # Cityscapes
