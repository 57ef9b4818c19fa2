# pickpoint yolov8s-pose-tomato: the YOLOv8 baseline of seed 001 Tables 3-5 ("YOLOv8",
# "YOLOv8-pose(s)"): stock Ultralytics yolov8-pose.yaml layout at scale s, with seed 001's 4 classes
# and 4 keypoints (§2.2) and RGB input. Build with pickpoint.models.create().

nc: 4 # tomato+stem, stem, tomato, unripe tomato (seed 001 §2.2)
kpt_shape: [4, 3] # pedicel, calyx, centre, bottom
channels: 3
input_order: BGR
input_encoding: rgb # pickpoint.rgbd.encodings: colour only
kpt_loss: oks
scales: # [depth, width, max_channels]
  s: [0.33, 0.50, 1024]
  n: [0.33, 0.25, 1024]
  m: [0.67, 0.75, 768]

backbone:
  - [-1, 1, Conv, [64, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [128, 3, 2]] # 1-P2/4
  - [-1, 3, C2f, [128, True]]
  - [-1, 1, Conv, [256, 3, 2]] # 3-P3/8
  - [-1, 6, C2f, [256, True]] # 4
  - [-1, 1, Conv, [512, 3, 2]] # 5-P4/16
  - [-1, 6, C2f, [512, True]] # 6
  - [-1, 1, Conv, [1024, 3, 2]] # 7-P5/32
  - [-1, 3, C2f, [1024, True]] # 8
  - [-1, 1, SPPF, [1024, 5]] # 9

head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 10
  - [[-1, 6], 1, Concat, [1]] # 11 cat backbone P4
  - [-1, 3, C2f, [512]] # 12
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 13
  - [[-1, 4], 1, Concat, [1]] # 14 cat backbone P3
  - [-1, 3, C2f, [256]] # 15 (P3/8-small)
  - [-1, 1, Conv, [256, 3, 2]] # 16
  - [[-1, 12], 1, Concat, [1]] # 17 cat head P4
  - [-1, 3, C2f, [512]] # 18 (P4/16-medium)
  - [-1, 1, Conv, [512, 3, 2]] # 19
  - [[-1, 9], 1, Concat, [1]] # 20 cat head P5
  - [-1, 3, C2f, [1024]] # 21 (P5/32-large)
  - [[15, 18, 21], 1, Pose, [nc, kpt_shape]] # 22 Pose(P3, P4, P5)
