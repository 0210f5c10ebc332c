# Seed 002 (002_5fee67a01e17e683.txt), Table 2, Table 1 and section 4: the AdaptIS-like model
# and Mask R-CNN on plant-cutting composites; PQ/SQ/RQ per class on normal vs complex
# occlusion test images, and the OoS statistics of the test data beside the seed's Table 1.
#   clutterkit experiment run occlusion --out X --scale smoke|cpu|paper
name: occlusion
title: "Occlusion handling of overlapped plant cuttings: PQ on normal vs complex occlusion"
seed_work: 002_5fee67a01e17e683.txt
summary: >-
  A plant-cutting composite training set (30 % complex-occlusion images, as the seed) trains
  the AdaptIS-like model in two stages (full network, then the point-proposal head) and Mask
  R-CNN; both are tested on a separate test set of half normal, half complex occlusion images
  (the seed's 50/50 test split) and scored with PQ/SQ/RQ per class and occlusion level.
scale_notes:
  smoke: "Smoke scale: 96x96 px composites, 3 training and 2 test images, 2 steps; the numbers only prove the pipeline runs."
  cpu: "CPU scale: 120 composites at the seed's 640x640 (108 train, 12 val) and a test set of 20 images (10 normal, 10 complex); the plant presets that train at native resolution (random 256/384 px crops, whole 640 px images at inference): AdaptIS-like on ResNet-18 FPN (configs/train/adaptis_plants.yaml) 450 + 90 steps, Mask R-CNN (configs/train/maskrcnn_plants.yaml: the mask head reads the RoI's pixels, the backbone half scale, a conv box head, AdamW) 900 steps, from random weights; about 30 min on 2 idle cores. Far from the seed's schedule (230 epochs on 5500 images): expect low PQ."
  paper: "Paper scale: 5500 training composites at 640x640 and a 100-image test set (50 normal, 50 complex, as the seed), AdaptIS ResNet-50 150000 + 10000 steps at batch 8 (the seed's 230 + 15 epochs), Mask R-CNN ResNet-50 40000 steps; AdaptIS from an ImageNet ResNet-50, Mask R-CNN from torchvision's MS-COCO model; expected about 1-2 GPU days for AdaptIS and 6 GPU hours for Mask R-CNN on one A100/H100-class GPU (an estimate, not measured)."
# Starting weights at the paper scale: seed 002 (§4.1) trains AdaptIS on a ResNet-50 without
# naming its start; AdaptIS's own recipe starts from an ImageNet ResNet, so stage 1 takes
# torchvision's (backbone_weights: IMAGENET1K_V1) and stage 2 starts from stage 1. The seed has
# no Mask R-CNN; ours starts where seed 000's does, torchvision's MS-COCO Mask R-CNN
# (weights: COCO_V1). Offline, the run stops before any stage with the files to put into
# torch's cache; --set pretrained=false trains from random weights instead.
datasets:
  - name: plants
    generator: plants
    seed: 0
    smoke: {num: 4, overrides: ["size=[96,96]", "instances=[2,3]", "splits=[3,1,0]"]}
    cpu: {num: 120, overrides: ["splits=[9,1,0]"]}
    paper: {num: 5500, overrides: ["splits=[10,1,0]"]}
  - name: plants_test
    generator: plants
    seed: 1
    overrides: [complex_fraction=0.5, "splits=[0,0,1]"]
    smoke: {num: 2, overrides: ["size=[96,96]", "instances=[2,3]"]}
    cpu: {num: 20}
    paper: {num: 100}
arms:
  - name: AdaptIS-stage1
    model: adaptis
    data: plants
    preset: configs/train/adaptis_tiny.yaml
    evaluate: false
    smoke: {steps: 2, overrides: [input_size=64, model.norm_radius=21.0, model.points_per_image=4, workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {preset: configs/train/adaptis_plants.yaml, steps: 450, overrides: [workers=1, val_every=0]}
    paper: {steps: 150000, backbone_weights: IMAGENET1K_V1, overrides: [model.backbone=resnet50, input_size=640, model.norm_radius=210.0, batch_size=8, lr=0.0005, optimizer=adamw]}
  - name: AdaptIS
    model: adaptis
    data: plants
    test: plants_test
    preset: configs/train/adaptis_tiny.yaml
    weights_from: AdaptIS-stage1
    overrides: [model.stage=proposals]
    smoke: {steps: 2, overrides: [input_size=64, model.norm_radius=21.0, model.points_per_image=4, workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {preset: configs/train/adaptis_plants.yaml, steps: 90, overrides: [workers=1, val_every=0, warmup_steps=10]}
    paper: {steps: 10000, overrides: [model.backbone=resnet50, input_size=640, model.norm_radius=210.0, batch_size=8, lr=0.0005, optimizer=adamw]}
  - name: MaskRCNN
    model: maskrcnn
    data: plants
    test: plants_test
    preset: configs/train/tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {preset: configs/train/maskrcnn_plants.yaml, steps: 900, overrides: [workers=1, val_every=0]}
    paper: {steps: 40000, weights: COCO_V1, overrides: [model.backbone=resnet50, input_size=640, model.fpn_channels=256, model.head_norm=false, model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4]}
claims:
  - id: pq_complex_close_to_normal
    statement: "AdaptIS segments complex occlusion about as well as normal occlusion (PQ things, within 5 points)"
    source: "002 Table 2"
    kind: close
    a: {target: AdaptIS, metric: "pq:complex*100"}
    b: {target: AdaptIS, metric: "pq:normal*100"}
    seed_a: 83.5
    seed_b: 82.9
    tolerance: 5.0
    floor: 50.0   # two PQs near 0 are close too: both must reach 50 for the claim to mean anything
seed_tables:
  - id: table2
    caption: "Panoptic segmentation (things, x100) on normal and complex occlusion"
    source: "002_5fee67a01e17e683.txt Table 2"
    header: ["normal PQ", "normal SQ", "normal RQ", "complex PQ", "complex SQ", "complex RQ"]
    metrics: ["pq:normal*100", "sq:normal*100", "rq:normal*100", "pq:complex*100", "sq:complex*100", "rq:complex*100"]
    digits: 1
    rows:
      - {label: Singularized Cutting, values: [85.8, 93.6, 91.7, 89.1, 94.5, 94.4], target: AdaptIS, metrics: ["pq:normal:Singularized Cutting*100", "sq:normal:Singularized Cutting*100", "rq:normal:Singularized Cutting*100", "pq:complex:Singularized Cutting*100", "sq:complex:Singularized Cutting*100", "rq:complex:Singularized Cutting*100"]}
      - {label: Remains, values: [91.0, 94.0, 96.9, 86.0, 94.1, 91.4], target: AdaptIS, metrics: ["pq:normal:Remains*100", "sq:normal:Remains*100", "rq:normal:Remains*100", "pq:complex:Remains*100", "sq:complex:Remains*100", "rq:complex:Remains*100"]}
      - {label: Occluded Cutting, values: [76.5, 88.5, 86.5, 72.0, 83.2, 86.5], target: AdaptIS, metrics: ["pq:normal:Occluded Cutting*100", "sq:normal:Occluded Cutting*100", "rq:normal:Occluded Cutting*100", "pq:complex:Occluded Cutting*100", "sq:complex:Occluded Cutting*100", "rq:complex:Occluded Cutting*100"]}
      - {label: Target Cutting, values: [78.2, 89.9, 87.1, 86.8, 91.4, 95.0], target: AdaptIS, metrics: ["pq:normal:Target Cutting*100", "sq:normal:Target Cutting*100", "rq:normal:Target Cutting*100", "pq:complex:Target Cutting*100", "sq:complex:Target Cutting*100", "rq:complex:Target Cutting*100"]}
      - {label: Average (AdaptIS), values: [82.9, 91.5, 90.6, 83.5, 90.8, 91.8], target: AdaptIS}
      - {label: Average (Mask R-CNN; the seed has no such row), values: [null, null, null, null, null, null], target: MaskRCNN}
  - id: table1
    caption: "Mean overlap of sum (OoS) per image"
    source: "002_5fee67a01e17e683.txt Table 1"
    header: ["Bbox", "Convex"]
    metrics: ["oos:bbox:all", "oos:convex:all"]
    digits: 2
    rows:
      - {label: "COCO [28,29]", values: [0.14, 0.07]}
      - {label: "Cityscapes [28,30]", values: [0.15, 0.09]}
      - {label: "OC Human [15,28]", values: [0.25, 0.20]}
      - {label: "Occluded plants (normal occlusion)", values: [0.19, 0.13], target: AdaptIS, metrics: ["oos:bbox:normal", "oos:convex:normal"]}
      - {label: "Occluded plants (complex occlusion)", values: [0.28, 0.20], target: AdaptIS, metrics: ["oos:bbox:complex", "oos:convex:complex"]}
