# Seed 002 (002_5fee67a01e17e683.txt), Table 3 and section 4.2: CIP stem grasps of Target and
# Singularized cuttings on the GT masks and on the masks the occlusion experiment's model
# (AdaptIS-like, same datasets and settings as configs/experiments/occlusion.yaml) predicts;
# rectangle-metric grid (IoU 0.25/0.50/0.75 x angle 5/15/30/45 deg) and ms per image.
#   clutterkit experiment run cip --out X --scale smoke|cpu|paper
name: cip
title: "CIP grasp detection of plant cuttings: rectangle metric on GT and predicted masks"
seed_work: 002_5fee67a01e17e683.txt
summary: >-
  CIP grasps (clutterkit grasp plants) on the Target and Singularized cuttings of the
  occlusion experiment's test set, once on the GT masks (the detector alone) and once on the
  AdaptIS-like model's predicted masks (the seed's pipeline), scored with the rectangle metric.
  The AdaptIS arm repeats the occlusion recipe's (same datasets, seeds and settings), so
  its masks are those of the occlusion experiment.
scale_notes:
  smoke: "Smoke scale: 96x96 px, 3 training and 2 test images, 2 steps; the numbers only prove the pipeline runs."
  cpu: "CPU scale: as the occlusion experiment's AdaptIS (120 composites at 256x256, 20 test images, 200 + 40 steps); CIP itself takes milliseconds per image."
  paper: "Paper scale: as the occlusion experiment's paper scale (about 1-2 GPU days for AdaptIS, an estimate); CIP runs on the CPU (the seed: 15 ms per image on a Xeon Silver 4216)."
datasets:
  - name: plants
    generator: plants
    seed: 0
    smoke: {num: 4, overrides: ["size=[96,96]", "instances=[2,3]", "splits=[3,1,0]"]}
    cpu: {num: 120, overrides: ["size=[256,256]", "splits=[9,1,0]"]}
    paper: {num: 5500, overrides: ["splits=[10,1,0]"]}
  - name: plants_test
    generator: plants
    seed: 1
    overrides: [complex_fraction=0.5, "splits=[0,0,1]"]
    smoke: {num: 2, overrides: ["size=[96,96]", "instances=[2,3]"]}
    cpu: {num: 20, overrides: ["size=[256,256]"]}
    paper: {num: 100}
arms:
  - name: AdaptIS-stage1
    model: adaptis
    data: plants
    preset: configs/train/adaptis_tiny.yaml
    evaluate: false
    smoke: {steps: 2, overrides: [input_size=64, model.norm_radius=21.0, model.points_per_image=4, workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {steps: 200, overrides: [workers=1, val_every=0]}
    paper: {steps: 150000, overrides: [model.backbone=resnet50, input_size=640, model.norm_radius=210.0, batch_size=8, lr=0.0005, optimizer=adamw]}
  - name: AdaptIS
    model: adaptis
    data: plants
    test: plants_test
    preset: configs/train/adaptis_tiny.yaml
    weights_from: AdaptIS-stage1
    overrides: [model.stage=proposals]
    smoke: {steps: 2, overrides: [input_size=64, model.norm_radius=21.0, model.points_per_image=4, workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {steps: 40, overrides: [workers=1, val_every=0, warmup_steps=10]}
    paper: {steps: 10000, overrides: [model.backbone=resnet50, input_size=640, model.norm_radius=210.0, batch_size=8, lr=0.0005, optimizer=adamw]}
grasps:
  - {name: gt_masks, data: plants_test, masks: gt}
  - {name: predicted_masks, data: plants_test, masks: AdaptIS}
claims:
  - id: rectangle_metric_gt_masks
    statement: "CIP reaches 94 % on the rectangle metric at (30 deg, IoU 0.5) on GT masks (at least 89 %)"
    source: "002 Table 3"
    kind: at_least
    a: {target: gt_masks, metric: "grasp:0.5:30*100"}
    seed_a: 94
    tolerance: 5
  - id: rectangle_metric_predicted_masks
    statement: "CIP on the model's masks reaches 94 % at (30 deg, IoU 0.5) (at least 89 %)"
    source: "002 Table 3"
    kind: at_least
    a: {target: predicted_masks, metric: "grasp:0.5:30*100"}
    seed_a: 94
    tolerance: 5
seed_tables:
  - id: table3
    caption: "Rectangle metric [%] (rows IoU, columns angle criterion) and CIP ms per image"
    source: "002_5fee67a01e17e683.txt Table 3 and section 4.2 (15 ms per image)"
    header: ["angle 5", "angle 15", "angle 30", "angle 45", "ms/image"]
    digits: 0
    rows:
      - {label: "IoU 0.25", values: [68, 93, 95, 95, null]}
      - {label: "IoU 0.25 GT masks", target: gt_masks, values: [null, null, null, null, null], metrics: ["grasp:0.25:5*100", "grasp:0.25:15*100", "grasp:0.25:30*100", "grasp:0.25:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.25 predicted masks", target: predicted_masks, values: [null, null, null, null, null], metrics: ["grasp:0.25:5*100", "grasp:0.25:15*100", "grasp:0.25:30*100", "grasp:0.25:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.50", values: [67, 92, 94, 94, 15]}
      - {label: "IoU 0.50 GT masks", target: gt_masks, values: [null, null, null, null, null], metrics: ["grasp:0.5:5*100", "grasp:0.5:15*100", "grasp:0.5:30*100", "grasp:0.5:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.50 predicted masks", target: predicted_masks, values: [null, null, null, null, null], metrics: ["grasp:0.5:5*100", "grasp:0.5:15*100", "grasp:0.5:30*100", "grasp:0.5:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.75", values: [50, 66, 67, 67, null]}
      - {label: "IoU 0.75 GT masks", target: gt_masks, values: [null, null, null, null, null], metrics: ["grasp:0.75:5*100", "grasp:0.75:15*100", "grasp:0.75:30*100", "grasp:0.75:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.75 predicted masks", target: predicted_masks, values: [null, null, null, null, null], metrics: ["grasp:0.75:5*100", "grasp:0.75:15*100", "grasp:0.75:30*100", "grasp:0.75:45*100", grasp_ms_per_image]}
