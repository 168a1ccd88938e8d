"""The networks: escnn C_N and torchvision-style ResNet18 backbones, pose heads, E-PoseNet itself and its
state dicts. Imports torch and escnn, nothing else of eposenet_core but geometry (docs/architecture.md)."""
