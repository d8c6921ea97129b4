"""PyTorch reference of mmdet's ResNet (eval mode) with the CPFPN neck, written with torch.nn so
that state_dict() has mmdet's keys under img_backbone.* (conv1, bn1, layerN.B.convK / bnK,
layerN.0.downsample.0 / .1) and the neck's under img_neck.* (tests/reference/vovnet_ref.py's
CPFPN): layer3 and layer4 feed the neck, whose level 0 (stride 16) the head reads.

mmdet ResNet: the stem conv 7x7/2 (no bias) + BN + ReLU, max pool 3x3/2 padding 1; BasicBlock
(18, 34) or Bottleneck (50, 101, 152; style "pytorch": the stride in the 3x3, "caffe": in the
first 1x1); the first block of a stage downsamples its identity with a 1x1 conv + BN when the
stride or the width changes; out = relu(block + identity).
Run with Debian's /usr/bin/python3 (python3-torch).
"""
import torch.nn as nn

from vovnet_ref import CPFPN

BLOCKS = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3), 50: (3, 4, 6, 3), 101: (3, 4, 23, 3), 152: (3, 8, 36, 3)}


class Bottleneck(nn.Module):
    def __init__(self, inplanes, planes, stride, caffe):
        super().__init__()
        s1, s2 = (stride, 1) if caffe else (1, stride)
        self.conv1 = nn.Conv2d(inplanes, planes, 1, s1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, s2, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU()
        self.downsample = None
        if stride != 1 or inplanes != planes * 4:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes * 4, 1, stride, bias=False),
                                            nn.BatchNorm2d(planes * 4))

    def forward(self, x):
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + (x if self.downsample is None else self.downsample(x)))


class BasicBlock(nn.Module):
    def __init__(self, inplanes, planes, stride, caffe):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU()
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride, bias=False),
                                            nn.BatchNorm2d(planes))

    def forward(self, x):
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + (x if self.downsample is None else self.downsample(x)))


class ResNet(nn.Module):
    """Returns the outputs of layer3 and layer4."""

    def __init__(self, depth, caffe=False):
        super().__init__()
        block = Bottleneck if depth >= 50 else BasicBlock
        expansion = 4 if depth >= 50 else 1
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU()
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        inplanes = 64
        for i, n in enumerate(BLOCKS[depth]):
            planes = 64 << i
            layers = []
            for j in range(n):
                layers.append(block(inplanes, planes, 2 if (j == 0 and i > 0) else 1, caffe))
                inplanes = planes * expansion
            self.add_module(f"layer{i + 1}", nn.Sequential(*layers))
        self.out_channels = (256 * expansion, 512 * expansion)

    def forward(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer2(self.layer1(x))
        c3 = self.layer3(x)
        return [c3, self.layer4(c3)]


class ImageNet(nn.Module):
    """img_backbone + img_neck: normalised, padded images [N, 3, H, W] -> [N, C, H/16, W/16]."""

    def __init__(self, depth, embed_dims, caffe=False):
        super().__init__()
        self.img_backbone = ResNet(depth, caffe)
        self.img_neck = CPFPN(list(self.img_backbone.out_channels), embed_dims)

    def forward(self, x):
        return self.img_neck(self.img_backbone(x))
