# Seed 000 (000_ab76e0d81fdef510.txt), Tables 1-3, Figs 7 and 11-12: cucumber piles, YOLACT++ and
# Mask R-CNN, each on RGB and on F-RGBD (YRGBD, YRGB, MRGBD, MRGB), one label set for all four.
#   clutterkit experiment run frgbd --out X --scale smoke|cpu|paper
name: frgbd
title: "F-RGBD vs RGB, YOLACT++ vs Mask R-CNN on cucumber piles"
seed_work: 000_ab76e0d81fdef510.txt
summary: >-
  One synthetic cucumber-pile dataset (RGB and F-RGBD twins of every image, alpha 0.75) trains
  four arms; each is predicted on the same test split and scored with mask AP per IoU
  threshold (Table 1), mask IoU, continuity and FPS (Table 2) and grab-line errors from the
  predicted masks (Table 3, Figs 11-12).
scale_notes:
  smoke: "Smoke scale: 96x72 px, 4 images, 2-3 training steps; the numbers only prove the pipeline runs."
  cpu: "CPU scale: 120 piles of 1-12 cucumbers at the seed's 640x480 (96/12/12), YOLACT++ tiny (ResNet-18, 320 px) 300 steps at batch 4 and Mask R-CNN tiny (ResNet-18, 256 px) 600 steps at batch 2, from random weights; about 33 min on 2 idle cores (from the measured step rates; 105 min under load 4-5). (The first cpu scale, 160 piles of 1-50 at 320x240 and 300 steps, trained models that found almost nothing: mask AP50 <= 0.03.)"
  paper: "Paper scale: 600 images at 640x480 (8:1:1, as the seed), YOLACT++ ResNet-50 at 550 px and Mask R-CNN ResNet-50 at 640 px with the seed's anchors, 20000 steps each, Mask R-CNN from torchvision's MS-COCO model and YOLACT++ from an ImageNet ResNet-50 (torchvision has no MS-COCO YOLACT++); expected about 3-4 GPU hours per arm on one A100/H100-class GPU (an estimate, not measured)."
# Starting weights at the paper scale (§2.6.2: "a pre-trained model trained by the MSCOCO
# dataset was introduced ... all layers are set as trainable"): the Mask R-CNN arms start from
# torchvision's MS-COCO Mask R-CNN R50-FPN (weights: COCO_V1; every layer trains, BN frozen);
# the RPN and class heads whose shapes differ (the seed's 5 anchor ratios, 1 class) start
# fresh. torchvision has no MS-COCO YOLACT++, so the YOLACT++ arms start from its ImageNet
# ResNet-50 (backbone_weights: IMAGENET1K_V1), YOLACT's own starting point. Offline, the run
# stops before any stage with the files to put into torch's cache; --set pretrained=false
# trains every arm from random weights instead.
datasets:
  - name: cucumbers
    generator: cucumbers
    seed: 0
    smoke:
      num: 4
      overrides: [camera.width=96, camera.height=72, camera.fx=92.25, camera.fy=92.25,
                  pile.min=3, pile.max=4, physics.max_settle_steps=600, "splits=[2,1,1]"]
    cpu:
      num: 120
      overrides: [pile.max=12]
    paper:
      num: 600
arms:
  - name: YRGBD
    model: yolact
    data: cucumbers
    input: fused
    preset: configs/train/yolact_tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, model.input_size=64, "model.anchor_sizes=[4,8,16,32,64]", workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {steps: 300, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, backbone_weights: IMAGENET1K_V1, overrides: [model.backbone=resnet50, input_size=550, model.input_size=550, model.fpn_channels=256, model.num_prototypes=32, "model.anchor_sizes=[24,48,96,192,384]", model.dcn=true, lr=0.001, batch_size=8]}
  - name: YRGB
    model: yolact
    data: cucumbers
    input: rgb
    preset: configs/train/yolact_tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, model.input_size=64, "model.anchor_sizes=[4,8,16,32,64]", workers=0, val_every=0, warmup_steps=1, batch_size=1]}
    cpu: {steps: 300, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, backbone_weights: IMAGENET1K_V1, overrides: [model.backbone=resnet50, input_size=550, model.input_size=550, model.fpn_channels=256, model.num_prototypes=32, "model.anchor_sizes=[24,48,96,192,384]", model.dcn=true, lr=0.001, batch_size=8]}
  - name: MRGBD
    model: maskrcnn
    data: cucumbers
    input: fused
    preset: configs/train/tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {steps: 600, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, weights: COCO_V1, overrides: [model.backbone=resnet50, input_size=640, model.fpn_channels=256, model.head_norm=false, "model.anchor_sizes=[48,96,192,384,768]", "model.aspect_ratios=[0.333,0.5,1.0,2.0,3.0]", model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4]}
  - name: MRGB
    model: maskrcnn
    data: cucumbers
    input: rgb
    preset: configs/train/tiny.yaml
    smoke: {steps: 2, overrides: [input_size=64, "model.anchor_sizes=[8,16,32,64,128]", model.rpn_batch_size_per_image=64, model.box_batch_size_per_image=32, model.box_score_thresh=0.0, workers=0, val_every=0, warmup_steps=1, schedule=constant, lr=0.03, batch_size=1]}
    cpu: {steps: 600, overrides: [workers=1, val_every=0]}
    paper: {steps: 20000, weights: COCO_V1, overrides: [model.backbone=resnet50, input_size=640, model.fpn_channels=256, model.head_norm=false, "model.anchor_sizes=[48,96,192,384,768]", "model.aspect_ratios=[0.333,0.5,1.0,2.0,3.0]", model.box_representation_size=1024, model.mask_head_convs=4, model.mask_head_channels=256, lr=0.001, batch_size=4]}
claims:
  - id: frgbd_beats_rgb_yolact
    statement: "F-RGBD beats RGB for YOLACT++ (mask Mean@0.50)"
    source: "000 Table 1"
    kind: difference
    a: {target: YRGBD, metric: mask_mean_050}
    b: {target: YRGB, metric: mask_mean_050}
    seed_a: 0.6092
    seed_b: 0.5712
  - id: yolact_faster
    statement: "YOLACT++ is about 3.8x faster than Mask R-CNN (F-RGBD, FPS)"
    source: "000 Table 2"
    kind: ratio
    a: {target: YRGBD, metric: fps}
    b: {target: MRGBD, metric: fps}
    seed_a: 11.62
    seed_b: 3.06
seed_tables:
  - id: table1
    caption: "Mask AP at specific IoU thresholds"
    source: "000_ab76e0d81fdef510.txt Table 1"
    header: ["0.50", "0.55", "0.60", "0.65", "0.70", "0.75", "0.80", "0.85", "0.90", "0.95", "Mean@0.50", "Mean@0.80"]
    metrics: ["mask_ap:0.50", "mask_ap:0.55", "mask_ap:0.60", "mask_ap:0.65", "mask_ap:0.70", "mask_ap:0.75", "mask_ap:0.80", "mask_ap:0.85", "mask_ap:0.90", "mask_ap:0.95", mask_mean_050, mask_mean_080]
    digits: 4
    rows:
      - {label: YRGBD, target: YRGBD, values: [0.7407, 0.7407, 0.7407, 0.7321, 0.7321, 0.7321, 0.7219, 0.6566, 0.3150, 0.00, 0.6092, 0.4621]}
      - {label: YRGB, target: YRGB, values: [0.7168, 0.7088, 0.7088, 0.7088, 0.7002, 0.7002, 0.6792, 0.5571, 0.2319, 0.00, 0.5712, 0.3671]}
      - {label: MRGBD, target: MRGBD, values: [0.8855, 0.8855, 0.8855, 0.8855, 0.8642, 0.8258, 0.7772, 0.5255, 0.1365, 0.00, 0.6671, 0.3598]}
      - {label: MRGB, target: MRGB, values: [0.8864, 0.8835, 0.8835, 0.8835, 0.8378, 0.7902, 0.7172, 0.5675, 0.1504, 0.00, 0.6600, 0.3588]}
  - id: table2
    caption: "Mask IoU (mean, STD), ratio of continuity [%] and FPS"
    source: "000_ab76e0d81fdef510.txt Table 2"
    header: ["IoU mean", "IoU STD", "Continuity %", "FPS"]
    metrics: [mask_iou_mean, mask_iou_std, "continuity*100", fps]
    digits: 4
    rows:
      - {label: YRGBD, target: YRGBD, values: [0.8895, 0.0894, 93.62, 11.62]}
      - {label: YRGB, target: YRGB, values: [0.8677, 0.1500, 92.63, 12.04]}
      - {label: MRGBD, target: MRGBD, values: [0.8526, 0.1449, 80.17, 3.06]}
      - {label: MRGB, target: MRGB, values: [0.8480, 0.1634, 78.33, 3.83]}
  - id: table3
    caption: "Grab-line errors from the predicted masks (reference: annotation) and share of position errors < 10 px"
    source: "000_ab76e0d81fdef510.txt Table 3 and section 3.3.2"
    header: ["Position mean/px", "Position STD/px", "Angle mean/deg", "Angle STD/deg", "< 10 px %"]
    metrics: [grab_position_mean, grab_position_std, grab_angle_mean, grab_angle_std, "grab_below_10px*100"]
    digits: 2
    rows:
      - {label: YRGBD, target: YRGBD, values: [3.7941, 5.1552, 0.7357, 0.8860, 93.75]}
      - {label: YRGB, target: YRGB, values: [6.3814, 14.7962, 1.9502, 7.1231, 86.25]}
      - {label: MRGBD, target: MRGBD, values: [7.8367, 15.3753, 1.7870, 5.1424, 83.75]}
      - {label: MRGB, target: MRGB, values: [9.2062, 17.6933, 2.1865, 6.5587, 91.25]}
