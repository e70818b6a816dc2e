"""Devices the torch tests run on: the CPU always, CUDA when this machine has it."""

import torch

DEVICES = ["cpu", *(["cuda"] if torch.cuda.is_available() else [])]
