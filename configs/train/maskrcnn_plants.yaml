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
# Issue 28: AdamW at 1e-3 instead of SGD at 0.02 (same steps, warmup and cosine schedule).
# benchmarks/learning.py plant set: class-agnostic test mask AP50 0.241 -> 0.465, four-role
# 0.105 -> 0.179; on 60 unseen images (synth plants seed 1) 0.175 -> 0.268 and 0.140 -> 0.189,
# class-agnostic box AP50 0.355 -> 0.545 (README, "Plant cuttings: finding vs naming").
optimizer: adamw
lr: 0.001
warmup_steps: 50
schedule: cosine
# Issue 28: with the backbone at half scale (model.input_stride) a step costs 0.45 s at 2
# threads (0.78 s at native scale; measured on the same machine, data loading excluded):
# 900 steps took 772 s in `experiment run occlusion --scale cpu` (2 idle cores, 1 loader
# worker); 850 took 781 s in benchmarks/learning.py with another job on the cores (README,
# "Plant cuttings: finding vs naming").
max_steps: 900
log_every: 10
val_every: 100
ckpt_every: 100
val_max_images: 10
model:
  backbone: resnet18
  fpn_channels: 64
  head_norm: true           # BatchNorm in FPN + mask head: steady from random weights
  # Issue 28's ablation (README, "Plant cuttings: finding vs naming"): three changes that took
  # class-agnostic test mask AP50 from 0.001 to ~0.2:
  # - the mask head reads the RoI's own pixels beside the FPN features (a 4-6 px stem is under
  #   one FPN cell; with GT boxes, median mask IoU 0.04 -> 0.52 at 500 steps);
  # - the backbone sees the crops at half scale (the boxes of 23-270 px cuttings need no more)
  #   while the mask head's pixels stay native: 1.7x the steps in the same time;
  # - one box regression and one mask for all four roles (the roles name relations, not
  #   shapes), the classifier alone names the role.
  mask_pixels: true
  input_stride: 2
  shared_heads: true
  # Anchors sized to the cuttings at native scale: visible boxes of the default plant set
  # (clutterkit synth plants --num 100 --seed 0, 425 train boxes) have sqrt(w*h) 23-200 px
  # (median 135, 1st-99th percentile) and longest sides up to ~270 px; one size per P2..P6.
  anchor_sizes: [24, 48, 96, 192, 384]
  aspect_ratios: [0.5, 1.0, 2.0]   # h/w of those boxes: 0.38-2.4 (5th-95th percentile)
  # Thin parts: 28x28 mask RoIs give 56x56 masks, 2.7 px per cell on a median cutting
  # (torchvision's 28x28 masks: 5 px per cell, a stem's whole width).
  mask_roi_size: 28
  # Issue 28: pixels of p > 0.3 are the cutting's (torchvision: 0.5). Chosen on validation
  # images (100 val images of synth plants seed 1; the benchmark set's 10 val images peak at
  # the same value): class-agnostic mask AP50 0.180 / 0.226 at 0.5, 0.247 / 0.351 at 0.3, the
  # maximum of 0.15-0.5. The head's probabilities stay under 0.5 on stems a mask cell wide.
  # On 200 held-out images (synth seed 2), runs of training seed 0 / 1 / 2: 0.165 -> 0.220,
  # 0.236 -> 0.276, 0.109 -> 0.173 (README, "Plant cuttings: finding vs naming").
  mask_threshold: 0.3
  mask_head_convs: 2
  mask_head_channels: 64
  rpn_pre_nms_top_n_train: 600
  rpn_post_nms_top_n_train: 300
  rpn_pre_nms_top_n_test: 300
  rpn_post_nms_top_n_test: 150
  rpn_batch_size_per_image: 128
  box_batch_size_per_image: 64
  box_representation_size: 256
  # Issue 28: the box head is 4 3x3 convolutions of the FPN's 64 channels with BatchNorm and one
  # FC of 256 (torchvision's FastRCNNConvFCHead, the 4conv1fc head of training from scratch),
  # not two FC layers on the flattened RoI. On 200 held-out images (synth plants seed 2),
  # training seeds 0 / 1 / 2, class-agnostic mask AP50 0.174 / 0.257 / 0.129 -> 0.285 / 0.230 /
  # 0.242, four-role 0.079 / 0.146 / 0.114 -> 0.142 / 0.134 / 0.154 (README, "Plant cuttings:
  # finding vs naming"); a training step costs about 14 % more (1.12 vs 0.98 s at 1 thread
  # with another job on the cores).
  box_head_convs: 4
  box_detections_per_img: 50
