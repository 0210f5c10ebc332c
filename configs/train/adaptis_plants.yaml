# AdaptIS-like model for plant cuttings at their native resolution, on a CPU (issue 15).
# configs/train/adaptis_tiny.yaml runs at 128 px, where a 640 px plant image's 4-6 px stems
# become 1 px (PQ 7). Here training sees random native-scale crops (crop_size; 9 in 10 around a
# cutting, cut instances clipped, remnants under 24 px dropped: train/data.py "Native-scale
# crops") and validation / `clutterkit predict` whole 640x640 images (input_size 0).
#   Stage 1:  clutterkit train adaptis --data D --out R1 --config configs/train/adaptis_plants.yaml
#   Stage 2:  clutterkit train adaptis --data D --out R2 --config configs/train/adaptis_plants.yaml \
#               --weights R1/checkpoints/last.pt --set model.stage=proposals --set max_steps=90
optimizer: adamw
lr: 0.001
weight_decay: 0.0001
schedule: cosine
warmup_steps: 30
batch_size: 4
augment: flip
input_size: 0               # whole images at their stored size for validation and predict
crop_size: 256              # native-scale training crops
# 1.6 CPU-s per step at 1 thread (measured, data loading included): stage 1's 450 steps plus
# stage 2's 90 (benchmarks/learning.py runs a fifth of them) ≈ 15 min at one thread.
max_steps: 450
val_every: 150
ckpt_every: 150
val_max_images: 10
model:
  # ResNet-18 + FPN, features at stride 4 (masks upsampled to full size), not adaptis_tiny's
  # full-resolution U-Net: at 256 px crops a U-Net-16 step cost ~16 s against ~3.5 s here
  # (batch 4, one thread, both measured on the same busy machine), too slow for 15 min.
  backbone: resnet18
  fpn_channels: 64
  feature_channels: 16
  controller_channels: 64
  head_channels: 16
  head_layers: 2
  points_per_image: 12
  # Relative CoordConv radius ~ a cutting's size at native scale: visible boxes of the default
  # plant set have sqrt(w*h) 23-200 px, median 135 (clutterkit synth plants --num 100 --seed 0).
  norm_radius: 128.0
  # The mask loss is already one suited to thin parts: the normalised focal loss (γ 2), which
  # rescales the loss to the hard pixels (stem edges) instead of the easy background majority.
