"""The LEADER network: RPGE encoder (cyclic sparse U-Net) and multi-head max regressor."""

from leader.model.network import PRESETS, LeaderNet, NetworkConfig, NetworkOutput, make_config

__all__ = ["PRESETS", "LeaderNet", "NetworkConfig", "NetworkOutput", "make_config"]
