# Seed 001 (001_3a30fc69cbf3b219.txt), section 4.5 and Table 4.3: the target-driven grasping
# loop (Algorithms 1-4, active segmentation) in the four scenarios of section 4.4, with the
# oracle parts and with learned ones: a Mask R-CNN detector and a GR-ConvNet grasper trained
# on the sim camera's own frames (clutterkit synth sim, which builds the scenarios as a trial
# does and labels grasps with simulated close-lift-shake tests).
#   clutterkit experiment run grasp-loop --out X --scale smoke|cpu|paper
#       [--set objects=../shared/data/pybullet-object-models-ycb]   # real YCB meshes
name: grasp-loop
title: "Target-driven grasping in clutter with learned perception (Table 4.3)"
seed_work: 001_3a30fc69cbf3b219.txt
summary: >-
  One set of sim frames (the four scenarios in equal shares, grasp-labelled) trains the
  detector (Mask R-CNN tiny, from random weights) and the grasper (GR-ConvNet tiny, RGB-D);
  the detector is scored on held-out frames (mask AP) and the grasper with the rectangle
  metric. Then sim grasp runs the trials of every scenario three times: oracle detector and
  grasper (what the loop itself can do), learned detector with the oracle grasper
  (perception alone), and both learned (the thesis's system). The learned detector pushes
  (active segmentation) where its target mask is smaller than push_visibility of the
  target class's full size on the training frames. Without `--set objects=DIR` the
  objects are the built-in stand-ins.
detection_confidence: 0.8
scale_notes:
  smoke: "Smoke scale: 8 sim frames (one grasp test per object), 2 training steps per model, 1 trial per scenario; the numbers only prove the pipeline runs."
  cpu: "CPU scale: 480 sim frames (384 train / 48 val / 48 test) at the sim's 320x240 camera, grasp-labelled; Mask R-CNN tiny at 320 px 1500 steps and GR-ConvNet tiny at 128-px crops 600 steps, both from random weights; trials: 50 per scenario for both learned arms, 20 for the oracle. Measured with real meshes (objects set) on 2 idle cores: 53:55 wall (frames 536 s, detector 991 s, grasper 314 s, trials 79 + 507 + 786 s at 2 workers); the stand-ins are faster."
  paper: "Paper scale: 4000 frames, Mask R-CNN ResNet-50 at 448 px from torchvision's MS-COCO model (the thesis retrains the heads, Appendix A.1) 20000 steps, GR-ConvNet (C = 32) 20000 steps, and the thesis's trial counts (160 / 160 / 150 / 30, Table 4.3); a GPU for the training, many CPU workers for the trials (an estimate, not measured)."
datasets:
  - name: frames
    generator: sim
    seed: 0
    overrides: ["splits=[8,1,1]"]
    smoke: {num: 8, overrides: [grasps.tests=1, grasps.samples=20]}
    cpu: {num: 480}
    paper: {num: 4000}
arms:
  - name: Detector
    model: maskrcnn
    data: frames
    preset: configs/train/tiny.yaml
    overrides: [input_size=320, val_every=0, "model.anchor_sizes=[16,32,64,128,256]"]
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {steps: 1500, overrides: [workers=1]}
    paper: {steps: 20000, weights: COCO_V1, overrides: [model.backbone=resnet50, model.trainable_layers=0, input_size=448, model.fpn_channels=256, model.head_norm=false, model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4, augment=thesis]}
  - name: Grasper
    model: grconvnet
    data: frames
    input: rgbd
    preset: configs/train/grconvnet_tiny.yaml
    overrides: [val_every=0]
    smoke: {steps: 2, overrides: [input_size=64, batch_size=2, ckpt_every=1]}
    cpu: {steps: 600}
    paper: {steps: 20000, overrides: [model.channels=32, batch_size=8]}
trials:
  - name: Oracle
    detector: gt
    grasper: gt
    smoke: {trials: 1}
    cpu: {trials: 20}
    paper: {trials: 160}
  - name: LearnedDetector
    detector: Detector
    grasper: gt
    smoke: {trials: 1}
    cpu: {trials: 50}
    paper: {trials: 160}
  - name: Learned
    detector: Detector
    grasper: Grasper
    smoke: {trials: 1}
    cpu: {trials: 50}
    paper: {trials: 160}
claims:
  - id: learned_isolated
    statement: "The learned loop grasps isolated targets (Table 4.3: 94 %)"
    source: "001 Table 4.3"
    kind: at_least
    a: {target: Learned, metric: "success:isolated*100"}
    seed_a: 94
    tolerance: 10
  - id: learned_packed
    statement: "The learned loop grasps packed targets (Table 4.3: 89 %)"
    source: "001 Table 4.3"
    kind: at_least
    a: {target: Learned, metric: "success:packed*100"}
    seed_a: 89
    tolerance: 10
  - id: learned_piled
    statement: "The learned loop grasps piled targets (Table 4.3: 85 %)"
    source: "001 Table 4.3"
    kind: at_least
    a: {target: Learned, metric: "success:piled*100"}
    seed_a: 85
    tolerance: 10
  - id: learned_cluttered
    statement: "The learned loop grasps targets in clutter (Table 4.3: 80 %)"
    source: "001 Table 4.3"
    kind: at_least
    a: {target: Learned, metric: "success:cluttered*100"}
    seed_a: 80
    tolerance: 10
seed_tables:
  - id: table4_3
    caption: "Success rate per scenario, % (the seed's learned system; ours per trials entry)"
    source: "001_3a30fc69cbf3b219.txt Table 4.3 (section 4.5); intervals in the trials section"
    header: [Isolated, Packed, Piled, Cluttered]
    metrics: ["success:isolated*100", "success:packed*100", "success:piled*100", "success:cluttered*100"]
    digits: 0
    rows:
      - {label: "Thesis (Mask R-CNN + GR-ConvNet); ours: both learned", target: Learned, values: [94, 89, 85, 80]}
      - {label: "Oracle detector and grasper", target: Oracle, values: [null, null, null, null]}
      - {label: "Learned detector, oracle grasper", target: LearnedDetector, values: [null, null, null, null]}
  - id: table4_3_trials
    caption: "Experiments per scenario"
    source: "001_3a30fc69cbf3b219.txt Table 4.3"
    header: [Isolated, Packed, Piled, Cluttered]
    metrics: ["trials:isolated", "trials:packed", "trials:piled", "trials:cluttered"]
    digits: 0
    rows:
      - {label: Thesis, target: Learned, values: [160, 160, 150, 30]}
