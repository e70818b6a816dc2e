"""Float64 geometry: SE(3), ground rectification, cylindrical projection, voxelization."""
