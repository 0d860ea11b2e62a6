"""The rod's mechanics (docs/model.md §3): rotations, the Kirchhoff rod and its box scheme, the
energy's descent and stability, the equilibrium ladder, and the mesh on material points."""
