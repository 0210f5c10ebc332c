# Tiny GR-ConvNet for CPU: learns in minutes on a `synth ycb --set grasps.enabled=true` set
# at the sim's 320x240 camera (f 307.5 px). C = 16 (notes/models.md §4: 0.48 M parameters),
# 128-px training crops around a labelled grasp (whole images at validation), flips and
# quarter turns. Width: 50 px = a width of 1 (a 10 cm opening is about 44 px here), and the
# angle/width losses are averaged over the labelled grasp regions (model.map_loss: grasp),
# which keeps the width map from collapsing to the background's 0 (grconvnet.py's doc).
input_size: 128
batch_size: 8
workers: 0
optimizer: adamw
lr: 0.001
weight_decay: 0.0
warmup_steps: 20
schedule: cosine
clip_grad_norm: 5.0
augment: flip
input: rgbd
max_steps: 500           # about 1.1 s a step on one loaded core at 128 px: ~9 min
log_every: 10
val_every: 250
ckpt_every: 250
val_max_images: 0
model:
  channels: 16
  dropout: 0.0
  width_scale: 50.0
  map_loss: grasp
