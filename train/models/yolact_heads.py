"""YOLACT++'s layers: the deformable convolution of its backbone, the protonet, the shared
prediction head and the fast mask re-scoring net (``shared/notes/models.md`` §1)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import DeformConv2d


class ModulatedDeformConv2d(DeformConv2d):
    """DCNv2: a deformable conv whose offsets and modulation come from a zero-initialised conv.

    At initialisation the offsets are 0 and the modulation sigmoid(0) = 0.5 everywhere, as in
    DCNv2. Input/output: float B×C×H×W. The deformable weight is ``self.weight`` (same name
    and shape as the plain conv it replaces, so ResNet weights load into it).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3,
                 stride: int = 1, padding: int = 1, dilation: int = 1, bias: bool = False):
        super().__init__(in_channels, out_channels, kernel_size, stride=stride,
                         padding=padding, dilation=dilation, bias=bias)
        taps = kernel_size * kernel_size
        self.offset_mask = nn.Conv2d(in_channels, 3 * taps, kernel_size, stride=stride,
                                     padding=padding, dilation=dilation, bias=True)
        nn.init.zeros_(self.offset_mask.weight)
        nn.init.zeros_(self.offset_mask.bias)

    def forward(self, x: Tensor) -> Tensor:  # type: ignore[override]
        taps = self.kernel_size[0] * self.kernel_size[1]
        out = self.offset_mask(x)
        offset, modulation = out[:, : 2 * taps], out[:, 2 * taps:]
        return super().forward(x, offset, torch.sigmoid(modulation))


def to_deformable(conv: nn.Conv2d) -> ModulatedDeformConv2d:
    dcn = ModulatedDeformConv2d(conv.in_channels, conv.out_channels, conv.kernel_size[0],
                                stride=conv.stride[0], padding=conv.padding[0],
                                dilation=conv.dilation[0], bias=conv.bias is not None)
    with torch.no_grad():
        dcn.weight.copy_(conv.weight)
        if conv.bias is not None:
            dcn.bias.copy_(conv.bias)
    return dcn


class ProtoNet(nn.Module):
    """On P3: 3×(3×3 conv + ReLU), bilinear ×2, 3×3 conv + ReLU, 1×1 conv → k, ReLU.

    Output: float B×k×(2·h3)×(2·w3), 1/4 of the input resolution.
    """

    def __init__(self, width: int, num_prototypes: int):
        super().__init__()
        self.before = nn.Sequential(*[m for _ in range(3) for m in
                                      (nn.Conv2d(width, width, 3, padding=1), nn.ReLU())])
        self.after = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.ReLU(),
                                   nn.Conv2d(width, num_prototypes, 1), nn.ReLU())

    def forward(self, p3: Tensor) -> Tensor:
        x = self.before(p3)
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        return self.after(x)


class PredictionHead(nn.Module):
    """Shared over levels: 3×3 conv + ReLU, then parallel 3×3 convs for box (4a), class
    ((C+1)a) and tanh mask coefficients (k·a), a = anchors per location."""

    def __init__(self, width: int, num_things: int, num_prototypes: int, anchors: int):
        super().__init__()
        self.num_classes, self.num_prototypes, self.anchors = num_things, num_prototypes, anchors
        self.upfeature = nn.Conv2d(width, width, 3, padding=1)
        self.box = nn.Conv2d(width, 4 * anchors, 3, padding=1)
        self.cls = nn.Conv2d(width, (num_things + 1) * anchors, 3, padding=1)
        self.coef = nn.Conv2d(width, num_prototypes * anchors, 3, padding=1)

    def forward(self, levels: list[Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """Levels → (box B×A×4, class logits B×A×(C+1), coefficients B×A×k), anchors ordered
        level, row, column, then (scale, ratio) as :func:`make_anchors` lists them."""
        boxes, logits, coefs = [], [], []
        for x in levels:
            x = F.relu(self.upfeature(x))
            b = x.shape[0]
            boxes.append(self.box(x).permute(0, 2, 3, 1).reshape(b, -1, 4))
            logits.append(self.cls(x).permute(0, 2, 3, 1).reshape(b, -1, self.num_classes + 1))
            coefs.append(torch.tanh(self.coef(x)).permute(0, 2, 3, 1)
                         .reshape(b, -1, self.num_prototypes))
        return torch.cat(boxes, 1), torch.cat(logits, 1), torch.cat(coefs, 1)


class MaskIoUNet(nn.Module):
    """YOLACT++'s fast mask re-scoring: 5×(3×3 stride-2 conv + ReLU; 8/16/32/64/128 ch), 1×1
    conv → C, global max-pool, sigmoid. Input float N×1×h×w (cropped masks before
    thresholding); output float N×C in (0, 1), the predicted IoU per class. Padding 1 (the
    original uses 0) so that prototype maps smaller than ~94 px still reach a 1×1 map.
    YOLACT ends in a ReLU instead of the sigmoid: early in training the true IoUs are ~0, the
    head learns to output 0, its ReLU dies there, and it never follows the IoUs as the masks
    improve (issue 20: loss_mask_iou rose 0.02 → 5.9 over 300 steps)."""

    def __init__(self, num_things: int):
        super().__init__()
        layers: list[nn.Module] = []
        channels = 1
        for width in (8, 16, 32, 64, 128):
            layers += [nn.Conv2d(channels, width, 3, stride=2, padding=1), nn.ReLU()]
            channels = width
        layers.append(nn.Conv2d(channels, num_things, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, masks: Tensor) -> Tensor:
        return torch.sigmoid(torch.amax(self.net(masks), dim=(2, 3)))
