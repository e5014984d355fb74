#!/usr/bin/env python3
"""Write the lifting cylinder of benches/peers/gpudem_spheres_250.toml as a closed STL tube
(inner face, outer face, top rim, bottom rim) for LIGGGHTS 3.8's mesh walls.

The faces are flat facets; the vertices sit at r / cos(pi / N), so that every facet's
distance from the axis is the exact radius gpudem uses (its cylinder is exact).
Units: m. Usage: make_tube_stl.py [inner_radius thickness height segments] > tube.stl
"""
import math
import sys

ri, t, h, n = 0.0165, 0.002, 0.250, 96
if len(sys.argv) == 5:
    ri, t, h, n = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
ro = ri + t
k = 1.0 / math.cos(math.pi / n)


def ring(r, z):
    return [(r * k * math.cos(2 * math.pi * i / n), r * k * math.sin(2 * math.pi * i / n), z) for i in range(n)]


def facet(out, a, b, c):
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    nx, ny, nz = u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]
    m = math.sqrt(nx * nx + ny * ny + nz * nz)
    out.append(f"facet normal {nx/m:.9e} {ny/m:.9e} {nz/m:.9e}\n outer loop\n")
    for p in (a, b, c):
        out.append(f"  vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}\n")
    out.append(" endloop\nendfacet\n")


ib, it, ob, ot = ring(ri, 0.0), ring(ri, h), ring(ro, 0.0), ring(ro, h)
out = ["solid tube\n"]
for i in range(n):
    j = (i + 1) % n
    facet(out, ib[i], it[i], ib[j]); facet(out, ib[j], it[i], it[j])  # inner face (normal inwards)
    facet(out, ob[i], ob[j], ot[i]); facet(out, ob[j], ot[j], ot[i])  # outer face
    facet(out, it[i], ot[i], it[j]); facet(out, it[j], ot[i], ot[j])  # top rim
    facet(out, ib[i], ib[j], ob[i]); facet(out, ib[j], ob[j], ob[i])  # bottom rim
out.append("endsolid tube\n")
sys.stdout.write("".join(out))
