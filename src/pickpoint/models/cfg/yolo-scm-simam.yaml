# pickpoint yolo-scm-simam: the "+SimAM" row of seed 003's ablation (§3.1, Table 5): YOLO11s
# detection with SimAM attention only - no CMUNeXt block, Ultralytics' CIoU box loss - 1 class.
# SimAM sits where yolo-scm.yaml puts it (pickpoint's choice, the seed gives no placement):
# after each of the three neck outputs, right before Detect. SimAM is parameter-free, so the
# counts equal YOLO11s' (9.413 M, 21.4 GFLOPs at 640 fused, docs/models.md). Layers 0-22 are
# Ultralytics' yolo11.yaml unchanged; see docs/seed003-experiments.md.

nc: 1 # lychee
channels: 3
input_order: BGR
input_encoding: rgb # pickpoint.rgbd.encodings: colour only
method: scm # pickpoint.pipeline.methods.scm (seed 003 §3.2-3.4)
box_loss: ciou # the +MPDIoU row is yolo-scm.yaml; a training argument overrides it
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
  - [-1, 1, Conv, [1024, 3, 2]] # 7-P5/32
  - [-1, 2, C3k2, [1024, True]] # 8
  - [-1, 1, SPPF, [1024, 5]] # 9
  - [-1, 2, C2PSA, [1024]] # 10

head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 6], 1, Concat, [1]] # cat backbone P4
  - [-1, 2, C3k2, [512, False]] # 13
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 4], 1, Concat, [1]] # cat backbone P3
  - [-1, 2, C3k2, [256, False]] # 16 (P3/8-small)
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 13], 1, Concat, [1]] # cat head P4
  - [-1, 2, C3k2, [512, False]] # 19 (P4/16-medium)
  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 10], 1, Concat, [1]] # cat head P5
  - [-1, 2, C3k2, [1024, True]] # 22 (P5/32-large)
  - [16, 1, SimAM, []] # 23
  - [19, 1, SimAM, []] # 24
  - [22, 1, SimAM, []] # 25
  - [[23, 24, 25], 1, Detect, [nc]] # Detect(P3, P4, P5)
