# GR-ConvNet as Kumra, Joshi and Sahin (IROS 2020) trained it (notes/models.md §4), for a GPU:
# C = 32, dropout 0.1, Adam lr 1e-3 (AdamW with no weight decay is Adam), batch 8, 50 epochs x
# 1000 batches, the paper's loss (smooth-L1 of the four maps over every pixel) and width
# normalisation (112 px = 1 at a 224-px input). Input: 224-px crops (Cornell); for the
# Jacquard setting: --set input_size=300 --set model.dropout=0.
input_size: 224
batch_size: 8
workers: 4
optimizer: adamw
lr: 0.001
weight_decay: 0.0
warmup_steps: 0
schedule: constant
clip_grad_norm: 0.0
augment: flip
input: rgbd
max_steps: 50000
log_every: 50
val_every: 1000
ckpt_every: 1000
val_max_images: 0
model:
  channels: 32
  dropout: 0.1
  width_scale: 112.0
  map_loss: all
