"""Studies built on the shoot: linear stability (docs/model.md §10), tip metrics, sweeps,
figures and recordings. Nothing below this floor imports it."""
