"""Meshing engines: each applies a `mesher.plan.MeshPlan` to the BREP with one mesh
generator and hands its raw arrays to `mesher.build`.

- `gmsh/`: gmsh (the `gmsh-pp` and `gmsh-qqs` backends);
- `netgen/`: netgen (the `netgen` backend), in a worker process of its own.

`base` holds what every engine shares (options, result, errors); the registry of
backend names is `mesher.backends.BACKENDS`.
"""
