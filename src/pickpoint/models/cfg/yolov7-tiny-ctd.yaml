# pickpoint yolov7-tiny-ctd: YOLOv7-tiny-CTD of seed 002 §2.2.5, as an Ultralytics YAML.
# The YOLOv7-tiny backbone and neck (ELAN-tiny blocks, max-pool down-sampling, SPPCSPC-tiny,
# LeakyReLU(0.1)) written with Ultralytics' built-in Conv / Concat / nn.MaxPool2d / nn.Upsample.
# (1) 4-channel input (seed 002 §2.2.5 (1)): the 'ctd' input encoding of pickpoint.rgbd,
#     L, a, b and the normal-angle code inside the Lab/depth ROI (pickpoint.rgbd.ctd_input).
# (2) No "Objectness" output: Ultralytics' anchor-free Detect head has none (box + class only),
#     matching §2.2.5 (2). Classness (Eq. 10) and CWD-NMS (Eq. 11) are post-processing
#     steps, not layers: the `ctd` method (pickpoint.pipeline.methods.ctd, docs/seed002.md)
#     applies them to this network's raw candidates. 1 class (ripe cherry tomato).
# Scale s is YOLOv7-tiny's own width (1.0); n halves it.

nc: 1 # cherry tomato
channels: 4
input_order: LabN # network tensor channel order: L, a, b, normal-angle code
input_encoding: ctd # pickpoint.rgbd.encodings: Lab + masked normal angle (seed 002 §2.2.5 (1))
method: ctd # pickpoint.pipeline.methods: Classness, CWD-NMS, diameter (seed 002 §2.2.5, §2.4)
activation: nn.LeakyReLU(0.1)
scales: # [depth, width, max_channels]
  s: [1.00, 1.00, 1024]
  n: [1.00, 0.50, 1024]

backbone:
  - [-1, 1, Conv, [32, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [64, 3, 2]] # 1-P2/4
  - [-1, 1, Conv, [32, 1, 1]] # ELAN-tiny
  - [-2, 1, Conv, [32, 1, 1]]
  - [-1, 1, Conv, [32, 3, 1]]
  - [-1, 1, Conv, [32, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [64, 1, 1]] # 7
  - [-1, 1, nn.MaxPool2d, [2, 2]] # 8-P3/8
  - [-1, 1, Conv, [64, 1, 1]]
  - [-2, 1, Conv, [64, 1, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [128, 1, 1]] # 14
  - [-1, 1, nn.MaxPool2d, [2, 2]] # 15-P4/16
  - [-1, 1, Conv, [128, 1, 1]]
  - [-2, 1, Conv, [128, 1, 1]]
  - [-1, 1, Conv, [128, 3, 1]]
  - [-1, 1, Conv, [128, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [256, 1, 1]] # 21
  - [-1, 1, nn.MaxPool2d, [2, 2]] # 22-P5/32
  - [-1, 1, Conv, [256, 1, 1]]
  - [-2, 1, Conv, [256, 1, 1]]
  - [-1, 1, Conv, [256, 3, 1]]
  - [-1, 1, Conv, [256, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [512, 1, 1]] # 28

head:
  - [-1, 1, Conv, [256, 1, 1]] # 29 SPPCSPC-tiny
  - [-2, 1, Conv, [256, 1, 1]]
  - [-1, 1, nn.MaxPool2d, [5, 1, 2]]
  - [-2, 1, nn.MaxPool2d, [9, 1, 4]]
  - [-3, 1, nn.MaxPool2d, [13, 1, 6]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [256, 1, 1]]
  - [[-1, -7], 1, Concat, [1]]
  - [-1, 1, Conv, [256, 1, 1]] # 37
  - [-1, 1, Conv, [128, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [21, 1, Conv, [128, 1, 1]] # route backbone P4
  - [[-1, -2], 1, Concat, [1]]
  - [-1, 1, Conv, [64, 1, 1]]
  - [-2, 1, Conv, [64, 1, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [128, 1, 1]] # 47
  - [-1, 1, Conv, [64, 1, 1]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [14, 1, Conv, [64, 1, 1]] # route backbone P3
  - [[-1, -2], 1, Concat, [1]]
  - [-1, 1, Conv, [32, 1, 1]]
  - [-2, 1, Conv, [32, 1, 1]]
  - [-1, 1, Conv, [32, 3, 1]]
  - [-1, 1, Conv, [32, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [64, 1, 1]] # 57
  - [-1, 1, Conv, [128, 3, 2]]
  - [[-1, 47], 1, Concat, [1]]
  - [-1, 1, Conv, [64, 1, 1]]
  - [-2, 1, Conv, [64, 1, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [-1, 1, Conv, [64, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [128, 1, 1]] # 65
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 37], 1, Concat, [1]]
  - [-1, 1, Conv, [128, 1, 1]]
  - [-2, 1, Conv, [128, 1, 1]]
  - [-1, 1, Conv, [128, 3, 1]]
  - [-1, 1, Conv, [128, 3, 1]]
  - [[-1, -2, -3, -4], 1, Concat, [1]]
  - [-1, 1, Conv, [256, 1, 1]] # 73
  - [57, 1, Conv, [128, 3, 1]] # 74 P3 out
  - [65, 1, Conv, [256, 3, 1]] # 75 P4 out
  - [73, 1, Conv, [512, 3, 1]] # 76 P5 out
  - [[74, 75, 76], 1, Detect, [nc]] # anchor-free Detect(P3, P4, P5), no objectness
