# A paddle rotor along x: a square shaft and 4 paddles, binary STL in mm.
import struct, math, sys
cy, cz = float(sys.argv[1]), float(sys.argv[2])   # axis position, mm
R = float(sys.argv[3])        # paddle tip radius, mm
half_x = float(sys.argv[4])   # half length along x, mm
out = sys.argv[5]
npad = 4
tris = []
def box(c, u, v, w):
    # box centred at c with half-axes u, v, w (vectors)
    P = lambda a, b, d: tuple(c[i] + a*u[i] + b*v[i] + d*w[i] for i in range(3))
    corners = {(a,b,d): P(a,b,d) for a in (-1,1) for b in (-1,1) for d in (-1,1)}
    faces = [((-1,-1,-1),(-1,1,-1),(-1,1,1),(-1,-1,1)), ((1,-1,-1),(1,-1,1),(1,1,1),(1,1,-1)),
             ((-1,-1,-1),(-1,-1,1),(1,-1,1),(1,-1,-1)), ((-1,1,-1),(1,1,-1),(1,1,1),(-1,1,1)),
             ((-1,-1,-1),(1,-1,-1),(1,1,-1),(-1,1,-1)), ((-1,-1,1),(-1,1,1),(1,1,1),(1,-1,1))]
    for f in faces:
        q = [corners[k] for k in f]
        tris.append((q[0], q[1], q[2])); tris.append((q[0], q[2], q[3]))
c = (0.0, cy, cz)
box(c, (half_x,0,0), (0,2,0), (0,0,2))  # shaft 4 mm square
for k in range(npad):
    a = 2*math.pi*k/npad + math.pi/4
    d = (0, math.cos(a), math.sin(a)); n = (0, -math.sin(a), math.cos(a))
    mid = (R/2 + 1)
    cc = (0.0, cy + d[1]*mid, cz + d[2]*mid)
    box(cc, (half_x,0,0), tuple(x*(R/2 - 1) for x in d), tuple(x*0.75 for x in n))
with open(out, 'wb') as f:
    f.write(b'agitator'.ljust(80, b' ')); f.write(struct.pack('<I', len(tris)))
    for t in tris:
        f.write(struct.pack('<3f', 0, 0, 0))
        for p in t: f.write(struct.pack('<3f', *p))
        f.write(b'\0\0')
print(len(tris), 'triangles')
