# Mask R-CNN for plant cuttings at their native resolution, on a CPU (issue 15).
# The cuttings' stems are 4-6 px wide at the generator's 640 px; configs/train/tiny.yaml squeezes
# 640 -> 256 px, where they shrink to 1-2 px and mask AP stays near 0. Here nothing is resampled:
# training sees random 384x384 crops of the stored pixels (crop_size; 9 in 10 placed around an
# instance, cut instances clipped, remnants under 24 px dropped: train/data.py "Native-scale
# crops"), validation and `clutterkit predict` see whole 640x640 images (input_size 0).
#   clutterkit train maskrcnn --config configs/train/maskrcnn_plants.yaml --data D --out R
input_size: 0               # whole images at their stored size for validation and predict
crop_size: 384              # native-scale training crops: a cutting (boxes up to ~270 px) fits
batch_size: 2
workers: 2
augment: flip
lr: 0.02
warmup_steps: 50
schedule: cosine
# 1.9 CPU-s per step at 1 thread (measured, data loading included): 500 steps = 16 min at one
# thread, ~11 min with benchmarks/learning.py's 2 threads + 2 loader workers on 2 idle cores.
max_steps: 500
log_every: 10
val_every: 100
ckpt_every: 100
val_max_images: 10
model:
  backbone: resnet18
  fpn_channels: 64
  head_norm: true           # BatchNorm in FPN + mask head: steady from random weights
  # Anchors sized to the cuttings at native scale: visible boxes of the default plant set
  # (clutterkit synth plants --num 100 --seed 0, 425 train boxes) have sqrt(w*h) 23-200 px
  # (median 135, 1st-99th percentile) and longest sides up to ~270 px; one size per P2..P6.
  anchor_sizes: [24, 48, 96, 192, 384]
  aspect_ratios: [0.5, 1.0, 2.0]   # h/w of those boxes: 0.38-2.4 (5th-95th percentile)
  # Thin parts: 28x28 mask RoIs give 56x56 masks, 2.7 px per cell on a median cutting
  # (torchvision's 28x28 masks: 5 px per cell, a stem's whole width).
  mask_roi_size: 28
  mask_head_convs: 2
  mask_head_channels: 64
  rpn_pre_nms_top_n_train: 600
  rpn_post_nms_top_n_train: 300
  rpn_pre_nms_top_n_test: 300
  rpn_post_nms_top_n_test: 150
  rpn_batch_size_per_image: 128
  box_batch_size_per_image: 64
  box_representation_size: 256
  box_detections_per_img: 50
