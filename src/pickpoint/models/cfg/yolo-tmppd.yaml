# pickpoint yolo-tmppd: YOLO-TMPPD of seed 001 §2.5 (Figure 5), YOLOv8s-Pose based.
# - DWConv (Ultralytics' channel-by-channel DWConv) replaces the backbone's down-sampling convs,
#   layers 1, 3, 5, 7 (seed 001 §2.5.1). The abstract says "DWConv ... substitute[s] the C2f module";
#   the counts say otherwise: replacing the four strided 3x3 convs gives exactly Table 3's YOLO-DWConv
#   row (11.42 M -> 9.87 M, 29.6 -> 25.9 GFLOPs), so that is what this config does.
# - CARAFE (k_up 5, k_enc 3, c_mid 64) for both up-sampling steps, whose outputs are concatenated with
#   layers 6 and 4 (seed 001 §2.5.2), +0.17 M as Table 4's v3 row.
# - CBAM after the three neck outputs (layers 16, 20, 24 here; seed 001 §2.5.3).
# 4 classes, 4 keypoints (seed 001 §2.3/§2.5). RGB input as in the paper; create(..., channels=4)
# builds the same network for RGB-D.

nc: 4 # tomato+stem, stem, tomato, unripe tomato
kpt_shape: [4, 3] # pedicel, calyx, centre, bottom
channels: 3
input_order: BGR
input_encoding: rgb # pickpoint.rgbd.encodings: colour only
kpt_loss: oks
method: tmppd # pickpoint.pipeline.methods: grasp points by angle bisectors, cut point, yield (seed 001 §3.5)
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
  - [-1, 1, CARAFE, [2, 5, 3, 64]] # 10 content-aware up-sampling x2
  - [[-1, 6], 1, Concat, [1]] # cat backbone P4
  - [-1, 3, C2f, [512]] # 12
  - [-1, 1, CARAFE, [2, 5, 3, 64]] # 13
  - [[-1, 4], 1, Concat, [1]] # cat backbone P3
  - [-1, 3, C2f, [256]] # 15 (P3/8-small)
  - [-1, 1, CBAM, [16, 7]] # 16
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 12], 1, Concat, [1]] # cat head P4
  - [-1, 3, C2f, [512]] # 19 (P4/16-medium)
  - [-1, 1, CBAM, [16, 7]] # 20
  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 9], 1, Concat, [1]] # cat head P5
  - [-1, 3, C2f, [1024]] # 23 (P5/32-large)
  - [-1, 1, CBAM, [16, 7]] # 24
  - [[16, 20, 24], 1, Pose, [nc, kpt_shape]] # Pose(P3, P4, P5)
