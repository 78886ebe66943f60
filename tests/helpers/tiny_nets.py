"""Tiny learners shared by the collector tests (importable by spawned worker processes)."""

from torch import nn


class PixelMeanNet(nn.Module):
    """pixels (B, H, W, 3) uint8 -> 4 logits, from the mean colour."""

    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(3, 4)

    def forward(self, pixels):
        return self.fc(pixels.float().mean((1, 2)) / 255.0)
