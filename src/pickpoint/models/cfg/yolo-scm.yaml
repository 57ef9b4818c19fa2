# pickpoint yolo-scm: YOLO-SCM of seed 003 (§1 contributions, §3.1, §3.5, §4): YOLO11s detection
# with SimAM attention, CMUNeXt large-kernel blocks and the MPDIoU box loss, 1 class (lychee).
# The seed text gives no layer placement, only "about 23 GFLOPs" (§3.5), so pickpoint chooses:
# - one CMUNeXt block (7x7 depth-wise + inverted 1x1 bottleneck, residual) inserted after the P4/16
#   C3k2 of the backbone (layer 7), feeding both the P5 branch and the neck's P4 concat. Of the
#   placements measured (replace P3/P4/P5 C3k2: 25.9/22.3/22.3 GFLOPs; insert at P4: 23.4) this is
#   the one that matches the paper's ~23 GFLOPs with the smallest parameter increase (+0.53 M);
# - SimAM (parameter-free) after each of the three neck outputs, right before Detect.
# This lands at ~23 GFLOPs at 640 (docs/models.md); see docs/decisions.md "Models".

nc: 1 # lychee
channels: 3
input_order: BGR
input_encoding: rgb # pickpoint.rgbd.encodings: colour only
method: scm # pickpoint.pipeline.methods.scm (seed 003 §3.2-3.4)
box_loss: mpdiou # ciou | mpdiou (seed 003); a training argument overrides it
scales: # [depth, width, max_channels]
  s: [0.50, 0.50, 1024]
  n: [0.50, 0.25, 1024]
  m: [0.50, 1.00, 512]

backbone:
  - [-1, 1, Conv, [64, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [128, 3, 2]] # 1-P2/4
  - [-1, 2, C3k2, [256, False, 0.25]]
  - [-1, 1, Conv, [256, 3, 2]] # 3-P3/8
  - [-1, 2, C3k2, [512, False, 0.25]] # 4
  - [-1, 1, Conv, [512, 3, 2]] # 5-P4/16
  - [-1, 2, C3k2, [512, True]] # 6
  - [-1, 1, CMUNeXt, [512, 7]] # 7 CMUNeXt block at P4
  - [-1, 1, Conv, [1024, 3, 2]] # 8-P5/32
  - [-1, 2, C3k2, [1024, True]] # 9
  - [-1, 1, SPPF, [1024, 5]] # 10
  - [-1, 2, C2PSA, [1024]] # 11

head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 7], 1, Concat, [1]] # cat backbone P4
  - [-1, 2, C3k2, [512, False]] # 14
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 4], 1, Concat, [1]] # cat backbone P3
  - [-1, 2, C3k2, [256, False]] # 17 (P3/8-small)
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 14], 1, Concat, [1]] # cat head P4
  - [-1, 2, C3k2, [512, False]] # 20 (P4/16-medium)
  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 11], 1, Concat, [1]] # cat head P5
  - [-1, 2, C3k2, [1024, True]] # 23 (P5/32-large)
  - [17, 1, SimAM, []] # 24
  - [20, 1, SimAM, []] # 25
  - [23, 1, SimAM, []] # 26
  - [[24, 25, 26], 1, Detect, [nc]] # Detect(P3, P4, P5)
