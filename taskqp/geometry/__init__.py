"""Geometry: the pair table's compiled distance kernels (``pair_kernels``: capsule–point, ``solid_kernels``:
capsule–capsule/box), convex hulls of mesh links (``hulls``), GJK (``convex_kernels``) and the exact hull rows of
the pair table (``hull_table``)."""
