"""Numpy-only core: mean value coordinates, their gradients and Hessians (no bpy here)."""
