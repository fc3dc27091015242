"""Neural blocks of a NavNet: observation encoders, the map CNN of f_Z, and f_R.

Shapes follow the project convention: batch first, grid tensors ``(B, C, M, N)``,
per-state tensors ``(B, L, M, N)`` and state-action tensors ``(B, A, L, M, N)``.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["ImageEncoder", "ConeEncoder", "MapEncoder", "RewardModel", "images_to_float"]


def images_to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 ``(..., H, W, 3)`` RGB images -> float ``(..., 3, H, W)`` centred on zero.

    Example:
        >>> images_to_float(torch.zeros(2, 60, 80, 3, dtype=torch.uint8)).shape
        torch.Size([2, 3, 60, 80])
    """
    if images.ndim < 3 or images.shape[-1] != 3:
        raise ValueError(f"images must have shape (..., H, W, 3), got {tuple(images.shape)}")
    x = images.float() if images.dtype != torch.uint8 else images.to(torch.float32) / 255.0
    return x.movedim(-1, -3) - 0.5


class ImageEncoder(nn.Module):
    """F_o: camera image -> feature vector (Figs. 4 and 5).

    Three conv + max-pool stages followed by a fully connected layer:
    ``cnn(5, c1)/2 - max(2) - cnn(3, c2) - max(2) - cnn(3, c3) - max(2) - fc(features)``.

    Args:
        image_shape: ``(H, W, 3)``.
        channels: filters of the three conv layers.
        features: output size.

    Shape:
        - Input: uint8 ``(B, H, W, 3)``.
        - Output: ``(B, features)``.

    Example:
        >>> enc = ImageEncoder((60, 80, 3), (8, 8, 8), 16)
        >>> enc(torch.zeros(2, 60, 80, 3, dtype=torch.uint8)).shape
        torch.Size([2, 16])
    """

    def __init__(self, image_shape=(60, 80, 3), channels=(16, 32, 32), features: int = 64) -> None:
        super().__init__()
        c1, c2, c3 = channels
        self.image_shape = tuple(image_shape)
        self.conv = nn.Sequential(
            nn.Conv2d(3, c1, 5, stride=2, padding=2), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(c2, c3, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2),
        )
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, 3, image_shape[0], image_shape[1])).numel()
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(flat, features), nn.ReLU(inplace=True))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or tuple(images.shape[1:]) != self.image_shape:
            raise ValueError(f"images must have shape (B, {', '.join(map(str, self.image_shape))}), "
                             f"got {tuple(images.shape)}")
        return self.fc(self.conv(images_to_float(images)))


class ConeEncoder(nn.Module):
    """Binary cone reading ``(B, bits)`` -> feature vector ``(B, features)`` (grid stage).

    Example:
        >>> ConeEncoder(9, 16)(torch.zeros(3, 9)).shape
        torch.Size([3, 16])
    """

    def __init__(self, bits: int = 9, features: int = 64) -> None:
        super().__init__()
        self.bits = bits
        self.net = nn.Sequential(nn.Linear(2 * bits, features), nn.ReLU(inplace=True))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        if observations.ndim != 2 or observations.shape[1] != self.bits:
            raise ValueError(f"observations must have shape (B, {self.bits}), got {tuple(observations.shape)}")
        obs = observations.float()
        # Both polarities, so "free" bits carry evidence as well as "occupied" ones.
        return self.net(torch.cat([obs, 1.0 - obs], dim=1))


class MapEncoder(nn.Module):
    """psi of f_Z: floor map -> one embedding per state ``(B, L, C, M, N)``.

    Three 'same' conv layers (receptive field 9 x 9, enough for what the robot sees a few
    cells ahead); the last has ``L * C`` channels, one embedding per orientation.

    Example:
        >>> MapEncoder(4, 8, 16)(torch.zeros(2, 19, 19)).shape
        torch.Size([2, 4, 8, 19, 19])
    """

    def __init__(self, num_orientations: int = 4, match_channels: int = 32, hidden: int = 32) -> None:
        super().__init__()
        self.num_orientations = num_orientations
        self.match_channels = match_channels
        self.net = nn.Sequential(
            nn.Conv2d(1, hidden, 5, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, num_orientations * match_channels, 3, padding=1),
        )

    def forward(self, floor_map: torch.Tensor) -> torch.Tensor:
        if floor_map.ndim != 3:
            raise ValueError(f"floor_map must have shape (B, M, N), got {tuple(floor_map.shape)}")
        b, m, n = floor_map.shape
        # Centred: free -1, occupied +1, so the conv zero padding reads as "unknown".
        x = floor_map.float().unsqueeze(1) * 2.0 - 1.0
        out = self.net(x)
        return out.view(b, self.num_orientations, self.match_channels, m, n)


class RewardModel(nn.Module):
    """f_R: two-layer CNN on (map, goal) -> rewards ``(B, A, L, M, N)``.

    Example:
        >>> RewardModel(4, 4, 8)(torch.zeros(2, 19, 19), torch.zeros(2, 19, 19)).shape
        torch.Size([2, 4, 4, 19, 19])
    """

    def __init__(self, num_actions: int = 4, num_orientations: int = 4, hidden: int = 32) -> None:
        super().__init__()
        self.num_actions = num_actions
        self.num_orientations = num_orientations
        self.net = nn.Sequential(
            nn.Conv2d(2, hidden, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, num_actions * num_orientations, 3, padding=1),
        )

    def forward(self, floor_map: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        if floor_map.ndim != 3 or goal.shape != floor_map.shape:
            raise ValueError(f"floor_map and goal must both have shape (B, M, N), got "
                             f"{tuple(floor_map.shape)} and {tuple(goal.shape)}")
        b, m, n = floor_map.shape
        out = self.net(torch.stack([floor_map.float(), goal.float()], dim=1))
        return out.view(b, self.num_actions, self.num_orientations, m, n)
