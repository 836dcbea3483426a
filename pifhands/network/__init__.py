"""Backbones, heads, losses, the model container and self-describing checkpoints."""
from pifhands.network.backbones import create_backbone, list_backbones, register_backbone
from pifhands.network.checkpoint import load_network, read_checkpoint, save_checkpoint
from pifhands.network.heads import HeadConfig, decode_fields
from pifhands.network.losses import LossConfig, composite_loss
from pifhands.network.model import NetworkConfig, PoseNetwork, create_network

__all__ = ["create_backbone", "list_backbones", "register_backbone", "load_network", "read_checkpoint",
           "save_checkpoint", "HeadConfig", "decode_fields", "LossConfig", "composite_loss", "NetworkConfig",
           "PoseNetwork", "create_network"]
