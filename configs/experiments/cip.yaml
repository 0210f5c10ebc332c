# Seed 002 (002_5fee67a01e17e683.txt), Table 3 and section 4.2: CIP stem grasps of Target and
# Singularized cuttings on the GT masks and on the masks the occlusion experiment's model
# (AdaptIS-like) predicts; rectangle-metric grid (IoU 0.25/0.50/0.75 x angle 5/15/30/45 deg)
# and ms per image. The datasets and AdaptIS arms are the occlusion recipe's own (`uses:`), so
# a finished occlusion run Y can lend them:
#   clutterkit experiment run cip --out X --scale smoke|cpu|paper [--reuse Y]
name: cip
title: "CIP grasp detection of plant cuttings: rectangle metric on GT and predicted masks"
seed_work: 002_5fee67a01e17e683.txt
summary: >-
  CIP grasps (clutterkit grasp plants) on the Target and Singularized cuttings of the
  occlusion experiment's test set, once on the GT masks (the detector alone) and once on the
  AdaptIS-like model's predicted masks (the seed's pipeline), scored with the rectangle metric.
  The datasets and the two AdaptIS stages are taken from the occlusion recipe as they stand
  there (same seeds and settings at every scale), so its masks are those of the occlusion
  experiment; with --reuse they are read from a finished occlusion run.
scale_notes:
  smoke: "Smoke scale: the occlusion recipe's smoke datasets and AdaptIS arms (96 px, a few images, 2 steps); the numbers only prove the pipeline runs (CIP's rectangles are 1.5 px high at 96 px)."
  cpu: "CPU scale: the occlusion recipe's cpu datasets and AdaptIS arms (see the size table below; 640 px, the seed's size, so CIP keeps the seed's settings); CIP itself takes milliseconds per image. With --reuse they come from an occlusion run and cost nothing here."
  paper: "Paper scale: the occlusion recipe's paper scale (about 1-2 GPU days for AdaptIS, an estimate); CIP runs on the CPU (the seed: 15 ms per image on a Xeon Silver 4216)."
uses:
  recipe: occlusion
  datasets: [plants, plants_test]
  arms: [AdaptIS-stage1, AdaptIS, MaskRCNN]
# CIP's pixel sizes are set for 640-px images and clutterkit.grasp.cip_config scales them by
# s = image size / 640 (kernels rounded to odd sizes, at least 1 px). The generator scales its
# stems the same way (3.5-7 px at 640) but draws them at least 1 px and in whole pixels, so
# at s < 1 CIP's filters cut real stems. Per scale, in 640-px units (CIP scales them back):
#   stem_width_range_px max = (ceil(7 s) + 1) / s: the widest stem as drawn, whole pixels,
#       plus 1 px for a stem crossing the pixel grid at a slant (s = 0.4: 4 px -> 10;
#       s = 0.15: 3 px -> 20); min stays the seed's 2.
#   gripper_opening_px = max x 20 / 7: the seed's opening-to-widest-stem ratio (28, 57).
#   leaf_kernel_px = max + 2: as the seed's 9 = 7 + 2, so the leaf opening still removes
#       the widest stem (12, 22).
#   smoothing_kernel_px = 1: the seed's 5-px median scales to 3 px at s = 0.4, which erases
#       the 1-px stems and stem ends the generator draws there (at s = 0.15 it scales to
#       1 px already; set anyway so both small scales run the same filters).
#   cpu and paper (s = 1, 640 px images): the seed's values, no overrides.
# Measured on GT masks (a 20-image test set at 256 px, 42 cuttings, when the cpu scale was
# 256 px): rectangle metric at (IoU 0.5, 30 deg) 12 % with the seed's values scaled alone, 40 %
# with max 10 / opening 28 / leaf 12 / smoothing 1; the same set drawn at 640 px gave 77 %
# with the seed's values. Those 640-px misses were grasps on petioles and stem ends: the CIR,
# centred on the box, missed stems that lie at one side of it (leaves spread to one side),
# and the most-clearance tie-break ran to the bare cut end. Issue 28 (clutterkit.grasp.cip):
# CIP locates the main stem (the skeleton's longest path in stem-like pixels), centres the
# CIR on it horizontally (same 0.5 x 0.9), lets only grasps on it compete and breaks OGI ties
# by the most room (distance to the nearest leaf or petiole pixel or main-stem end). Seed's
# values, cpu scale (640 px, plants_test: 20 images, 48 cuttings): 77 % -> 100 % at (0.5, 30);
# a second set (seed 2, 40 images, 92 cuttings): 70 % -> 97 %; at 256 px with the overrides
# above 40 % -> 40 % (IoU 0.25: 55 % -> 71 %). cir_centre=box tie_break=clearance restores
# the old decision (benchmarks/cip.py prints both).
grasps:
  - name: gt_masks
    data: plants_test
    masks: gt
    smoke: {overrides: ["stem_width_range_px=[2,20]", gripper_opening_px=57, leaf_kernel_px=22, smoothing_kernel_px=1]}
    cpu: {overrides: []}
    paper: {overrides: []}
  - name: predicted_masks
    data: plants_test
    masks: AdaptIS
    smoke: {overrides: ["stem_width_range_px=[2,20]", gripper_opening_px=57, leaf_kernel_px=22, smoothing_kernel_px=1]}
    cpu: {overrides: []}
    paper: {overrides: []}
  # Not in the seed: the same CIP on the occlusion recipe's Mask R-CNN masks and roles (its
  # plant preset learns the cuttings' masks from their pixels, issue 28), beside AdaptIS's.
  - name: maskrcnn_masks
    data: plants_test
    masks: MaskRCNN
    smoke: {overrides: ["stem_width_range_px=[2,20]", gripper_opening_px=57, leaf_kernel_px=22, smoothing_kernel_px=1]}
    cpu: {overrides: []}
    paper: {overrides: []}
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
      - {label: "IoU 0.50 Mask R-CNN masks", target: maskrcnn_masks, values: [null, null, null, null, null], metrics: ["grasp:0.5:5*100", "grasp:0.5:15*100", "grasp:0.5:30*100", "grasp:0.5:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.75", values: [50, 66, 67, 67, null]}
      - {label: "IoU 0.75 GT masks", target: gt_masks, values: [null, null, null, null, null], metrics: ["grasp:0.75:5*100", "grasp:0.75:15*100", "grasp:0.75:30*100", "grasp:0.75:45*100", grasp_ms_per_image]}
      - {label: "IoU 0.75 predicted masks", target: predicted_masks, values: [null, null, null, null, null], metrics: ["grasp:0.75:5*100", "grasp:0.75:15*100", "grasp:0.75:30*100", "grasp:0.75:45*100", grasp_ms_per_image]}
