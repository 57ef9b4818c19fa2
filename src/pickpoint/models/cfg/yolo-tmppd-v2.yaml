# pickpoint yolo-tmppd-v2: seed 001 Table 4 YOLO-TMPPD(v2) = +DWConv +CBAM: yolo-tmppd-v1 with CBAM
# (Woo et al., r 16, 7x7) after the three neck outputs (seed 001 §2.5: layers 16, 20, 24), nearest
# up-sampling as in YOLOv8. 4 classes, 4 keypoints, RGB.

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
  - [-1, 1, DWConv, [128, 3, 2]] # 1-P2/4
  - [-1, 3, C2f, [128, True]]
  - [-1, 1, DWConv, [256, 3, 2]] # 3-P3/8
  - [-1, 6, C2f, [256, True]] # 4
  - [-1, 1, DWConv, [512, 3, 2]] # 5-P4/16
  - [-1, 6, C2f, [512, True]] # 6
  - [-1, 1, DWConv, [1024, 3, 2]] # 7-P5/32
  - [-1, 3, C2f, [1024, True]] # 8
  - [-1, 1, SPPF, [1024, 5]] # 9

head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 10
  - [[-1, 6], 1, Concat, [1]] # 11 cat backbone P4
  - [-1, 3, C2f, [512]] # 12
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 13
  - [[-1, 4], 1, Concat, [1]] # 14 cat backbone P3
  - [-1, 3, C2f, [256]] # 15 (P3/8-small)
  - [-1, 1, CBAM, [16, 7]] # 16
  - [-1, 1, Conv, [256, 3, 2]] # 17
  - [[-1, 12], 1, Concat, [1]] # 18 cat head P4
  - [-1, 3, C2f, [512]] # 19 (P4/16-medium)
  - [-1, 1, CBAM, [16, 7]] # 20
  - [-1, 1, Conv, [512, 3, 2]] # 21
  - [[-1, 9], 1, Concat, [1]] # 22 cat head P5
  - [-1, 3, C2f, [1024]] # 23 (P5/32-large)
  - [-1, 1, CBAM, [16, 7]] # 24
  - [[16, 20, 24], 1, Pose, [nc, kpt_shape]] # 25 Pose(P3, P4, P5)
