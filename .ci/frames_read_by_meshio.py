# Reads every frame of a compressed and an uncompressed run with meshio (an independent VTU
# reader, issue 18) and checks that both hold the same points, cells and arrays, and that the
# first is compressed. Usage: frames_read_by_meshio.py COMPRESSED_RUN PLAIN_RUN
import sys, glob, os, numpy as np, meshio
z, plain = sys.argv[1], sys.argv[2]
frames = sorted(glob.glob(os.path.join(z, "frames", "*.vtu")))
assert frames, "no frames"
for f in frames:
    a = meshio.read(f)
    b = meshio.read(os.path.join(plain, "frames", os.path.basename(f)))
    assert np.array_equal(a.points, b.points), f
    for name in b.point_data:
        assert np.array_equal(a.point_data[name], b.point_data[name]), (f, name)
    assert [c.type for c in a.cells] == [c.type for c in b.cells]
    for ca, cb in zip(a.cells, b.cells):
        assert np.array_equal(ca.data, cb.data)
    with open(f, "rb") as fh:
        head = fh.read(400)
    assert b"vtkZLibDataCompressor" in head, f
    print(os.path.basename(f), len(a.points), "points,", len(b.point_data), "point arrays equal,",
          os.path.getsize(f), "bytes vs", os.path.getsize(os.path.join(plain, "frames", os.path.basename(f))))
print("meshio", meshio.__version__, "read", len(frames), "compressed frames equal to the plain ones")
