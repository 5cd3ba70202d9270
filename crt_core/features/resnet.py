"""ResNet-50, the paper's backbone (He et al., CVPR 2016), with torchvision's state-dict key names.

Key layout (so that torchvision's ``resnet50`` ImageNet files load with a strict match): ``conv1, bn1``, four
stages ``layer1..layer4`` of Bottleneck blocks (3, 4, 6, 3 of them) with ``conv1/bn1`` (1x1), ``conv2/bn2``
(3x3, carrying the stride: the "ResNet v1.5" placement torchvision uses), ``conv3/bn3`` (1x1, 4x expansion) and
``downsample.0`` (1x1 conv) / ``downsample.1`` (BN) on the first block of each stage, then ``fc`` (1000, 2048).
torchvision itself cannot be imported beside torch 2.13 here (docs/design.md §2), hence this module.

Input normalisation: the ImageNet mean/std in the [0, 1] scale, as torchvision's weights expect.
"""
from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

RESNET50_LAYERS = (3, 4, 6, 3)
RESNET50_FEAT_DIM = 2048
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# torchvision's ResNet50_Weights.IMAGENET1K_V1 (top-1 76.13%).
RESNET50_URL = "https://download.pytorch.org/models/resnet50-0676ba61.pth"
RESNET50_FILE = "resnet50-0676ba61.pth"


class Bottleneck(nn.Module):
    """1x1 reduce → 3x3 (stride here) → 1x1 expand (4x), BN after each, ReLU, identity or projected shortcut."""

    expansion = 4

    def __init__(self, in_ch: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out_ch = width * self.expansion
        self.conv1 = nn.Conv2d(in_ch, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, out_ch, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(out_ch))

    def forward(self, x: Tensor) -> Tensor:
        h = F.relu(self.bn1(self.conv1(x)))
        h = F.relu(self.bn2(self.conv2(h)))
        h = self.bn3(self.conv3(h))
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(h + shortcut)


class ResNet50(nn.Module):
    """``features(x)``: conv5 (B, 2048, H/32, W/32); ``forward``: ImageNet logits (B, 1000)."""

    feat_dim = RESNET50_FEAT_DIM

    def __init__(self, num_classes: int = 1000) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        in_ch = 64
        for i, (blocks, width) in enumerate(zip(RESNET50_LAYERS, (64, 128, 256, 512))):
            stride = 1 if i == 0 else 2
            stage = []
            for j in range(blocks):
                stage.append(Bottleneck(in_ch, width, stride if j == 0 else 1))
                in_ch = width * Bottleneck.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*stage))
        self.fc = nn.Linear(in_ch, num_classes)
        for m in self.modules():  # He init, as torchvision does; only matters for random weights
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def features(self, x: Tensor) -> Tensor:
        """x (B, 3, H, W) normalised → conv5 (B, 2048, ceil(H/32), ceil(W/32))."""
        h = F.relu(self.bn1(self.conv1(x)))
        h = F.max_pool2d(h, kernel_size=3, stride=2, padding=1)
        for stage in (self.layer1, self.layer2, self.layer3, self.layer4):
            h = stage(h)
        return h

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.features(x).mean(dim=(2, 3)))
