"""The adapters' training losses: L_O (orthogonality of 3D-GA and the local adapter) and L_3D (alignment
of 2D-LA with the frozen 3D-LA)."""
