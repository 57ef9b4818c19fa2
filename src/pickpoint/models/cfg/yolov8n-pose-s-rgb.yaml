# pickpoint yolov8n-pose-s-rgb: Seed 000 Table 1 ablation '+S': YOLOv8n-Pose with C2f-Star, RGB input.
# Seed 000 §2.2: YOLOv8-Pose; S = C2f-Star in backbone and neck (§2.2.2), C = coordinate
# attention before SPPF (§2.2.3), D = 4-channel RGB-D input (§2.2.1), L = L1 keypoint loss (§2.2.4).
# 2 classes (pickable, non-pickable bunch), 1 picking point. Build with pickpoint.models.create().

nc: 2 # pickable, non-pickable
kpt_shape: [1, 3] # one picking point (x, y, visible)
channels: 3
input_order: BGR # network tensor channel order (Ultralytics BGR convention)
input_encoding: rgb # pickpoint.rgbd.encodings: colour only
method: starbl # pickpoint.pipeline.methods: post-processing of seed 000 (pickable split, cutting point)
kpt_loss: oks # oks | l1 (seed 000 §2.2.4); a training argument overrides it
scales: # [depth, width, max_channels]
  n: [0.33, 0.25, 1024]
  s: [0.33, 0.50, 1024]
  m: [0.67, 0.75, 768]

backbone:
  - [-1, 1, Conv, [64, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [128, 3, 2]] # 1-P2/4
  - [-1, 3, C2fStar, [128, True]]
  - [-1, 1, Conv, [256, 3, 2]] # 3-P3/8
  - [-1, 6, C2fStar, [256, True]] # 4
  - [-1, 1, Conv, [512, 3, 2]] # 5-P4/16
  - [-1, 6, C2fStar, [512, True]] # 6
  - [-1, 1, Conv, [1024, 3, 2]] # 7-P5/32
  - [-1, 3, C2fStar, [1024, True]] # 8
  - [-1, 1, SPPF, [1024, 5]] # 9

head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 6], 1, Concat, [1]] # cat backbone P4
  - [-1, 3, C2fStar, [512, True]] # 12
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 4], 1, Concat, [1]] # cat backbone P3
  - [-1, 3, C2fStar, [256, True]] # 15 (P3/8-small)
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 12], 1, Concat, [1]] # cat head P4
  - [-1, 3, C2fStar, [512, True]] # 18 (P4/16-medium)
  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 9], 1, Concat, [1]] # cat head P5
  - [-1, 3, C2fStar, [1024, True]] # 21 (P5/32-large)
  - [[15, 18, 21], 1, Pose, [nc, kpt_shape]] # Pose(P3, P4, P5)
