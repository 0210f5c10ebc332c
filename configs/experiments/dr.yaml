# Seed 001 (001_3a30fc69cbf3b219.txt), section 4.6 and Table 4.4: Mask R-CNN trained on the
# standard (plain background) and on the domain-randomised (textured background) YCB sets,
# both tested on one held-out test set: single objects on a flat table colour neither set
# saw (greenish, the plain set's is grey 128) under lighting outside both sets' ranges
# (brighter, lower, more coloured lights). The thesis's detection test: every GT instance is
# one test, correct when a detection of confidence >= 0.8 has its class and mask IoU >= 0.5.
#   clutterkit experiment run dr --out X --scale smoke|cpu|paper
name: dr
title: "Domain randomisation vs standard training data for Mask R-CNN on YCB objects"
seed_work: 001_3a30fc69cbf3b219.txt
summary: >-
  Two training sets of single YCB objects (stand-in meshes unless objects.root names real
  ones), one over a plain grey background and one over the 252-texture bank, train one Mask
  R-CNN each; both are scored on a held-out test set whose background colour and lighting
  neither training set saw (the test set's generator overrides, in dataset.json and card.md).
  synth ycb has no held-out texture bank (the procedural bank's textures depend only on their
  index), so the held-out background is a flat colour outside the plain set's.
detection_confidence: 0.8
scale_notes:
  smoke: "Smoke scale: 96x72 px, 3 training images per set, 2 test images, 2 steps; the numbers only prove the pipeline runs."
  cpu: "CPU scale: 160 training images per set (10 per object) at 320x240, 48 test images (3 per object), Mask R-CNN tiny (ResNet-18, 256 px) 900 steps each from random weights (the learning benchmark's Mask R-CNN schedule); about 20 min on 2 idle cores (from the measured step rates; 40 min under load 3-5). (The first cpu scale trained 300 steps: neither model was usable.)"
  paper: "Paper scale: 1600 training images per set (100 per object, the thesis's), the 208-image test (16 objects x 13 instances), Mask R-CNN ResNet-50 at 448 px with the thesis's Appendix A.1 settings, 20000 steps each, the heads and FPN fine-tuned from torchvision's MS-COCO model; expected about 3 GPU hours per arm on one A100/H100-class GPU (an estimate, not measured)."
# Starting weights at the paper scale: Appendix A.1 does not name them, but §3.1.2 says the
# training "consists of retraining the network heads on the custom data in order to finetune
# the network" (Matterport's Mask R-CNN, whose heads-only training starts from its MS-COCO
# weights). So both arms start from torchvision's MS-COCO Mask R-CNN (weights: COCO_V1; R50-FPN,
# torchvision has no COCO R101) and train the heads and FPN only (model.trainable_layers=0;
# TRAIN_BN False: BN frozen). Offline, the run stops before any stage with the files to put
# into torch's cache; --set pretrained=false trains from random weights instead.
datasets:
  - name: standard
    generator: ycb
    seed: 0
    config: configs/synth/ycb.yaml
    overrides: [background=plain, per_object=null]
    smoke: {num: 4, overrides: [camera.width=96, camera.height=72, camera.fx=92.25, camera.fy=92.25, physics.max_settle_steps=400, physics.steps_per_wave=30, "splits=[3,1,0]"]}
    cpu: {num: 160, overrides: [camera.width=320, camera.height=240, camera.fx=307.5, camera.fy=307.5, "splits=[9,1,0]"]}
    paper: {num: 1600, overrides: [per_object=100, "splits=[9,1,0]"]}
  - name: randomized
    generator: ycb
    seed: 0
    config: configs/synth/ycb.yaml
    overrides: [background=textured, per_object=null]
    smoke: {num: 4, overrides: [camera.width=96, camera.height=72, camera.fx=92.25, camera.fy=92.25, physics.max_settle_steps=400, physics.steps_per_wave=30, "splits=[3,1,0]"]}
    cpu: {num: 160, overrides: [camera.width=320, camera.height=240, camera.fx=307.5, camera.fy=307.5, "splits=[9,1,0]"]}
    paper: {num: 1600, overrides: [per_object=100, "splits=[9,1,0]"]}
  - name: heldout_test
    generator: ycb
    seed: 7
    config: configs/synth/ycb.yaml
    overrides: [background=plain, "plain_color=[70,110,60]", "lights.intensity=[3.5,5.0]", "lights.elevation_deg=[15.0,34.0]", lights.color_jitter=0.4, "lights.ambient=[0.4,0.55]", per_object=null, "splits=[0,0,1]"]
    smoke: {num: 2, overrides: [camera.width=96, camera.height=72, camera.fx=92.25, camera.fy=92.25, physics.max_settle_steps=400, physics.steps_per_wave=30]}
    cpu: {num: 48, overrides: [camera.width=320, camera.height=240, camera.fx=307.5, camera.fy=307.5, per_object=3]}
    paper: {num: 208, overrides: [per_object=13]}
arms:
  - name: Standard
    model: maskrcnn
    data: standard
    test: heldout_test
    preset: configs/train/tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {steps: 900, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, weights: COCO_V1, overrides: [model.backbone=resnet50, model.trainable_layers=0, input_size=448, model.fpn_channels=256, model.head_norm=false, model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4, augment=thesis]}
  - name: DomainRandomized
    model: maskrcnn
    data: randomized
    test: heldout_test
    preset: configs/train/tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {steps: 900, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, weights: COCO_V1, overrides: [model.backbone=resnet50, model.trainable_layers=0, input_size=448, model.fpn_channels=256, model.head_norm=false, model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4, augment=thesis]}
claims:
  - id: dr_beats_standard
    statement: "Domain randomisation beats standard data on held-out scenes (detection performance at confidence 0.8)"
    source: "001 Table 4.4"
    kind: difference
    a: {target: DomainRandomized, metric: "detection:performance*100"}
    b: {target: Standard, metric: "detection:performance*100"}
    seed_a: 78
    seed_b: 61
seed_tables:
  - id: table4_4
    caption: "Object detection tests at confidence 0.8 (performance = correct / instances, %) and mask AP"
    source: "001_3a30fc69cbf3b219.txt Table 4.4 (section 4.6); the thesis reports no mask AP"
    header: ["Instances", "Wrongly predicted", "Empty prediction", "Performance %", "Mask Mean@0.50"]
    metrics: ["detection:instances", "detection:wrong", "detection:empty", "detection:performance*100", mask_mean_050]
    digits: 2
    rows:
      - {label: Standard, target: Standard, values: [208, 4, 77, 61, null]}
      - {label: With Domain Randomization, target: DomainRandomized, values: [208, 6, 40, 78, null]}
