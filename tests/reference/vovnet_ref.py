"""PyTorch reference of the released image backbone and neck: VoVNetCP and CPFPN.

Written with torch.nn after the module tree of TRI-ML/VEDet (projects/mmdet3d_plugin/models/
backbones/vovnetcp.py, necks/cp_fpn.py), so that state_dict() has the released checkpoint's keys
under img_backbone.* and img_neck.*:

  stem:   stem_1 3x3/2, stem_2 3x3, stem_3 3x3/2 (conv, BatchNorm, ReLU)
  stageN: "Pooling" (max 3x3/2, ceil mode; not in stage2), then OSA blocks OSA{N}_{i}: layers
          of conv3x3-BN-ReLU, the concatenation of the block input and every layer output, a
          1x1 "concat" conv-BN-ReLU, the eSE gate (x * relu6(fc(mean(x)) + 3) / 6), and the
          block input added back in every block but the first of a stage
  CPFPN:  1x1 lateral convs (bias) of stage4 and stage5; lateral[0] += nearest upsampling of
          lateral[1]; fpn_convs[0] 3x3 (bias) on it is the stride-16 map the head reads

The depthwise specs (V-19-*dw-eSE) are not built (the runtime refuses them too).
Run with Debian's /usr/bin/python3 (python3-torch).
"""
from collections import OrderedDict

import torch
import torch.nn as nn
import torch.nn.functional as F

SPECS = {
    "V-19-slim-eSE": dict(stem=[64, 64, 128], conv=[64, 80, 96, 112], out=[112, 256, 384, 512],
                          layers=3, blocks=[1, 1, 1, 1]),
    "V-19-eSE": dict(stem=[64, 64, 128], conv=[128, 160, 192, 224], out=[256, 512, 768, 1024],
                     layers=3, blocks=[1, 1, 1, 1]),
    "V-39-eSE": dict(stem=[64, 64, 128], conv=[128, 160, 192, 224], out=[256, 512, 768, 1024],
                     layers=5, blocks=[1, 1, 2, 2]),
    "V-57-eSE": dict(stem=[64, 64, 128], conv=[128, 160, 192, 224], out=[256, 512, 768, 1024],
                     layers=5, blocks=[1, 1, 4, 3]),
    "V-99-eSE": dict(stem=[64, 64, 128], conv=[128, 160, 192, 224], out=[256, 512, 768, 1024],
                     layers=5, blocks=[1, 3, 9, 3]),
}


def conv_bn_relu(cin, cout, name, k, stride=1):
    return [(f"{name}/conv", nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)),
            (f"{name}/norm", nn.BatchNorm2d(cout)),
            (f"{name}/relu", nn.ReLU())]


class ESE(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.fc = nn.Conv2d(c, c, 1)

    def forward(self, x):
        g = self.fc(x.mean(dim=(2, 3), keepdim=True))
        return x * (F.relu6(g + 3.0) / 6.0)


class OSABlock(nn.Module):
    def __init__(self, cin, stage_ch, concat_ch, layers, name, identity):
        super().__init__()
        self.identity = identity
        self.layers = nn.ModuleList()
        c = cin
        for i in range(layers):
            self.layers.append(nn.Sequential(OrderedDict(conv_bn_relu(c, stage_ch, f"{name}_{i}", 3))))
            c = stage_ch
        self.concat = nn.Sequential(OrderedDict(conv_bn_relu(cin + layers * stage_ch, concat_ch,
                                                             f"{name}_concat", 1)))
        self.ese = ESE(concat_ch)

    def forward(self, x):
        outs = [x]
        y = x
        for layer in self.layers:
            y = layer(y)
            outs.append(y)
        y = self.ese(self.concat(torch.cat(outs, dim=1)))
        return y + x if self.identity else y


class VoVNetCP(nn.Module):
    """Returns the outputs of stage4 and stage5 (the released out_features)."""

    def __init__(self, spec):
        super().__init__()
        s = SPECS[spec]
        stem = conv_bn_relu(3, s["stem"][0], "stem_1", 3, 2)
        stem += conv_bn_relu(s["stem"][0], s["stem"][1], "stem_2", 3, 1)
        stem += conv_bn_relu(s["stem"][1], s["stem"][2], "stem_3", 3, 2)
        self.stem = nn.Sequential(OrderedDict(stem))
        cin = [s["stem"][2]] + s["out"][:-1]
        for i in range(4):
            n = i + 2
            stage = nn.Sequential()
            if n != 2:
                stage.add_module("Pooling", nn.MaxPool2d(3, 2, ceil_mode=True))
            for b in range(s["blocks"][i]):
                stage.add_module(f"OSA{n}_{b + 1}",
                                 OSABlock(cin[i] if b == 0 else s["out"][i], s["conv"][i], s["out"][i],
                                          s["layers"], f"OSA{n}_{b + 1}", identity=b > 0))
            self.add_module(f"stage{n}", stage)

    def forward(self, x):
        x = self.stem(x)
        x = self.stage3(self.stage2(x))
        s4 = self.stage4(x)
        return [s4, self.stage5(s4)]


class ConvModule(nn.Module):
    """mmcv's ConvModule without norm and activation: a conv with bias under `.conv`."""

    def __init__(self, cin, cout, k):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, 1, k // 2)

    def forward(self, x):
        return self.conv(x)


class CPFPN(nn.Module):
    def __init__(self, in_channels, out_channels):
        super().__init__()
        self.lateral_convs = nn.ModuleList([ConvModule(c, out_channels, 1) for c in in_channels])
        self.fpn_convs = nn.ModuleList([ConvModule(out_channels, out_channels, 3)])

    def forward(self, inputs):
        lat = [m(x) for m, x in zip(self.lateral_convs, inputs)]
        for i in range(len(lat) - 1, 0, -1):
            lat[i - 1] = lat[i - 1] + F.interpolate(lat[i], size=lat[i - 1].shape[2:], mode="nearest")
        return self.fpn_convs[0](lat[0])


class ImageNet(nn.Module):
    """img_backbone + img_neck: normalised, padded images [N, 3, H, W] -> [N, C, H/16, W/16]."""

    def __init__(self, spec, embed_dims):
        super().__init__()
        self.img_backbone = VoVNetCP(spec)
        out = SPECS[spec]["out"]
        self.img_neck = CPFPN([out[2], out[3]], embed_dims)

    def forward(self, x):
        return self.img_neck(self.img_backbone(x))


def randomize_(net, generator):
    """Weights that keep activations O(1) through 99 layers: He-scaled convs, BatchNorm with
    random affine parameters and running statistics (so folding them is exercised), eSE fc
    biases around 0 (gates spread over (0, 1))."""
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.Conv2d):
                fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
                m.weight.copy_(torch.randn(m.weight.shape, generator=generator) * (2.0 / fan_in) ** 0.5)
                if m.bias is not None:
                    m.bias.copy_(0.3 * torch.randn(m.bias.shape, generator=generator))
            elif isinstance(m, nn.BatchNorm2d):
                c = m.num_features
                m.weight.copy_(0.6 + 0.3 * torch.rand(c, generator=generator))
                m.bias.copy_(0.1 * torch.randn(c, generator=generator))
                m.running_mean.copy_(0.2 * torch.randn(c, generator=generator))
                m.running_var.copy_(0.5 + torch.rand(c, generator=generator))
                m.num_batches_tracked.fill_(84000)
    return net


def prepare(images_bgr_u8, mean, std, rgb, pad_hw):
    """uint8 [N, H, W, 3] (B, G, R as OpenCV reads) -> float32 [N, 3, pad_h, pad_w]: channel
    order as the network reads it, (x - mean) / std, zeros below and right (mmdet3d's
    NormalizeMultiviewImage then PadMultiViewImage)."""
    x = torch.from_numpy(images_bgr_u8).float()
    if rgb:
        x = x.flip(-1)
    x = (x - torch.tensor(mean, dtype=torch.float32)) / torch.tensor(std, dtype=torch.float32)
    x = x.permute(0, 3, 1, 2)
    return F.pad(x, (0, pad_hw[1] - x.shape[-1], 0, pad_hw[0] - x.shape[-2]))
