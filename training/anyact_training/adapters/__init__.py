"""The condition adapters on the frozen masked transformer: 3D-LA (local3d), 3D-GA (global) and 2D-LA (local2d)."""
