"""PLY / PCD / bin point files: exact round trips, foreign layouts, and errors naming the file."""

import struct

import numpy as np
import pytest

from fact.errors import FactError
from fact.io.lzf import lzf_decompress
from fact.io.pointcloud import LazyScans, read_cloud, read_pcd, read_ply, read_scan, write_points


def _cloud(n=500, dtype=np.float32, seed=0):
    rng = np.random.default_rng(seed)
    pts = (rng.normal(size=(n, 3)) * rng.uniform(0.01, 300.0, size=(n, 1))).astype(dtype)
    inten = rng.uniform(0, 255, n).astype(np.float32)
    colors = rng.integers(0, 256, (n, 3)).astype(np.uint8)
    return pts, inten, colors


@pytest.mark.parametrize("ext", [".ply", ".pcd"])
@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_ply_pcd_round_trip_exact(tmp_path, ext, binary, dtype):
    pts, inten, colors = _cloud(dtype=dtype)
    f = tmp_path / f"c{ext}"
    write_points(f, pts, inten, colors, binary=binary)
    c = read_cloud(f)
    assert c.points.dtype == dtype and np.array_equal(c.points, pts)
    assert np.array_equal(c.intensity, inten) and np.array_equal(c.colors, colors)
    write_points(f, pts, binary=binary)  # no intensity, no colours
    c = read_cloud(f)
    assert np.array_equal(c.points, pts) and c.intensity is None and c.colors is None


@pytest.mark.parametrize("ext", [".bin", ".pcd.bin", ".ply", ".pcd"])
def test_read_scan_round_trip(tmp_path, ext):
    pts, inten, _ = _cloud()
    f = tmp_path / f"000001{ext}"
    write_points(f, pts, inten)
    scan = read_scan(f)
    assert scan.points.dtype == np.float32 and np.array_equal(scan.points, pts)
    assert np.array_equal(scan.intensity, inten)
    pts[[1, 4]] = 0.0  # no-return markers: left out, the intensities of the rest stay with their points
    pts[2] = [0.0, 0.0, 1.0]  # a point with zeros in it is a point
    write_points(f, pts, inten)
    scan = read_scan(f)
    keep = np.r_[0, 2, 3, 5 : len(pts)]
    assert np.array_equal(scan.points, pts[keep]) and np.array_equal(scan.intensity, inten[keep])


def test_ply_skips_other_properties_and_elements(tmp_path):
    rows = [(1.5, -2.25, 3.0, 0.1, 7.0, 200), (4.0, 5.0, -6.5, 0.2, 8.0, 10)]
    head = (
        "ply\nformat ascii 1.0\ncomment made by hand\nelement camera 1\nproperty float fx\n"
        "element vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float intensity\nproperty uchar alpha\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = "500\n" + "".join(" ".join(str(v) for v in r) + "\n" for r in rows) + "3 0 1 1\n"
    (tmp_path / "a.ply").write_text(head + body)
    c = read_ply(tmp_path / "a.ply")
    assert c.points.dtype == np.float64
    assert np.array_equal(c.points, [r[:3] for r in rows]) and np.array_equal(c.intensity, [7.0, 8.0])
    # the same in binary big endian, with an element of scalars before the vertices
    rec = np.array(
        [r[:3] + (r[3], r[4], r[5]) for r in rows],
        dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("nx", ">f4"), ("intensity", ">f4"), ("alpha", "u1")],
    )
    head_b = head.replace("ascii", "binary_big_endian").replace("double", "float")
    data = head_b.encode() + np.array([500.0], ">f4").tobytes() + rec.tobytes() + bytes([3, 0, 0, 0, 0])
    (tmp_path / "b.ply").write_bytes(data)
    c = read_ply(tmp_path / "b.ply")
    assert c.points.dtype == np.float32 and np.array_equal(c.points, np.float32([r[:3] for r in rows]))


def test_pcd_extra_fields_counts_and_padding(tmp_path):
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS normal x y z _ intensity ring\nSIZE 4 8 8 8 1 4 2\nTYPE F F F F U F U\n"
        "COUNT 3 1 1 1 3 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n"
    )
    pts = [[1.25, 2.5, -3.0], [1e5 + 0.1, -7.0, 0.5]]
    (tmp_path / "a.pcd").write_text(
        head + "DATA ascii\n" + "".join(f"0 0 1 {p[0]} {p[1]} {p[2]} 0 0 0 {k + 1} 5\n" for k, p in enumerate(pts))
    )
    c = read_pcd(tmp_path / "a.pcd")
    assert np.array_equal(c.points, pts) and np.array_equal(c.intensity, [1.0, 2.0])
    dt = np.dtype(
        [("n", "<f4", (3,)), ("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("pad", "u1", (3,)), ("i", "<f4"), ("r", "<u2")]
    )
    rec = np.zeros(2, dt)
    rec["x"], rec["y"], rec["z"], rec["i"] = *np.transpose(pts), [1.0, 2.0]
    (tmp_path / "b.pcd").write_bytes((head + "DATA binary\n").encode() + rec.tobytes())
    c = read_pcd(tmp_path / "b.pcd")
    assert np.array_equal(c.points, pts) and np.array_equal(c.intensity, [1.0, 2.0])


def test_pcd_ascii_float_rgb_both_conventions(tmp_path):
    head = "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nPOINTS 2\nDATA ascii\n"
    bits = np.uint32([0x0A141E, 0xFF0080]).view(np.float32)  # Open3D: the packed bits printed as a float
    (tmp_path / "a.pcd").write_text(head + "".join(f"1 2 3 {b:.9g}\n" for b in bits))
    (tmp_path / "b.pcd").write_text(head + "1 2 3 660510\n1 2 3 16711808\n")  # PCL: the packed integer
    for f in ("a.pcd", "b.pcd"):
        assert read_pcd(tmp_path / f).colors.tolist() == [[10, 20, 30], [255, 0, 128]]


def test_open3d_reads_ours_and_we_read_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    # Open3D reads PLY doubles but only float32 PCD fields (F8 comes back as zeros)
    for ext, dtype in ((".ply", np.float64), (".pcd", np.float32)):
        pts, _, colors = _cloud(200, dtype=dtype)
        write_points(tmp_path / f"ours{ext}", pts, colors=colors)
        pc = o3d.io.read_point_cloud(str(tmp_path / f"ours{ext}"))
        assert np.array_equal(np.asarray(pc.points), pts.astype(np.float64))
        assert np.array_equal(np.round(np.asarray(pc.colors) * 255).astype(np.uint8), colors)
        o3d.io.write_point_cloud(str(tmp_path / f"o3d{ext}"), pc)
        c = read_cloud(tmp_path / f"o3d{ext}")
        assert np.array_equal(c.points.astype(dtype), pts) and np.array_equal(c.colors, colors)


def _fails(path, words, line=None):
    with pytest.raises(FactError, match=words) as err:
        read_scan(path)
    assert (f"{path}:{line}:" if line else f"{path}:") in str(err.value)


def test_bad_files_name_the_file(tmp_path):
    pts, inten, _ = _cloud(10)
    (tmp_path / "odd.bin").write_bytes(b"\0" * 20)
    _fails(tmp_path / "odd.bin", "multiple of 16")
    (tmp_path / "odd.pcd.bin").write_bytes(b"\0" * 32)
    _fails(tmp_path / "odd.pcd.bin", "multiple of 20")
    _fails(tmp_path / "missing.ply", "not found")
    with pytest.raises(FactError, match="unknown point cloud format '.xyz'"):
        read_scan(tmp_path / "a.xyz")
    with pytest.raises(FactError, match="unknown point cloud format"):
        write_points(tmp_path / "a.las", pts)
    bad = pts.copy()
    bad[3, 1] = np.nan
    for ext in (".ply", ".pcd"):
        (tmp_path / f"nan{ext}").write_bytes(b"")
        with pytest.raises(FactError, match="NaN"):
            write_points(tmp_path / f"nan{ext}", bad)
    bad[4, 0] = np.inf
    (tmp_path / "nan.bin").write_bytes(np.column_stack([bad, inten]).astype("<f4").tobytes())
    _fails(tmp_path / "nan.bin", "2 points with NaN or inf")
    (tmp_path / "nan.pcd").write_text(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA ascii\n1 2 3\nnan nan nan\n"
    )
    _fails(tmp_path / "nan.pcd", "NaN or inf")
    (tmp_path / "empty.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    _fails(tmp_path / "empty.ply", "no points")
    (tmp_path / "empty.bin").write_bytes(b"")
    _fails(tmp_path / "empty.bin", "no points")


def test_lzf_by_hand():
    # literal "abc", then a reference of length 4 + 2 one byte back (overlapping its output), then literal "d"
    data = bytes([2]) + b"abc" + bytes([4 << 5, 0]) + bytes([0]) + b"d"
    assert lzf_decompress(data, 10) == b"abc" + b"c" * 6 + b"d"
    # a reference of length 2 + 2 four bytes back (a plain copy), then one of length 7 + 1 + 2 (extra byte)
    data = bytes([3]) + b"wxyz" + bytes([2 << 5, 3]) + bytes([7 << 5, 1, 7])
    assert lzf_decompress(data, 18) == b"wxyz" * 4 + b"wx"
    with pytest.raises(ValueError, match="header says"):
        lzf_decompress(bytes([0]) + b"a", 2)


def test_we_read_open3d_binary_compressed_pcd(tmp_path):
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(4)
    pts = (rng.normal(size=(5000, 3)) * 20).astype(np.float64)
    pts[:2500] = np.round(pts[:2500], 1)  # repeated values: LZF back references
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.colors = o3d.utility.Vector3dVector(rng.uniform(size=(5000, 3)))
    path = tmp_path / "c.pcd"
    assert o3d.io.write_point_cloud(str(path), pc, compressed=True)
    assert b"DATA binary_compressed" in path.read_bytes()[:400]
    c = read_cloud(path)
    np.testing.assert_allclose(c.points, pts, rtol=0, atol=1e-4)  # open3d stores float32
    ours_plain = np.asarray(o3d.io.read_point_cloud(str(path)).colors)
    np.testing.assert_allclose(c.colors / 255.0, ours_plain, atol=1 / 255 + 1e-6)


def test_malformed_headers_and_data(tmp_path):
    ply = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    (tmp_path / "short.ply").write_text(ply + "1 2 3\n4 5\n")
    _fails(tmp_path / "short.ply", "expected 3 values, found 2", line=9)
    (tmp_path / "word.ply").write_text(ply + "1 2 3\n4 five 6\n")
    _fails(tmp_path / "word.ply", "numbers", line=9)
    (tmp_path / "few.ply").write_text(ply + "1 2 3\n")
    _fails(tmp_path / "few.ply", "expected 2 data lines")
    (tmp_path / "type.ply").write_text(ply.replace("float y", "float17 y"))
    _fails(tmp_path / "type.ply", "unknown PLY property type", line=5)
    (tmp_path / "noxyz.ply").write_text(ply.replace("float z", "float w") + "1 2 3\n4 5 6\n")
    _fails(tmp_path / "noxyz.ply", "no z field")
    (tmp_path / "magic.ply").write_text("plx\n" + ply[4:])
    _fails(tmp_path / "magic.ply", "not a PLY", line=1)
    (tmp_path / "nohead.ply").write_text("ply\nformat ascii 1.0\n")
    _fails(tmp_path / "nohead.ply", "not terminated")
    binply = ply.replace("ascii", "binary_little_endian")
    (tmp_path / "trunc.ply").write_bytes(binply.encode() + b"\0" * 20)
    _fails(tmp_path / "trunc.ply", "truncated")
    pcd = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
    comp = (pcd + "DATA binary_compressed\n").encode()
    (tmp_path / "comp.pcd").write_bytes(comp + struct.pack("<II", 14, 12) + bytes([11]) + b"\0" * 11)
    _fails(tmp_path / "comp.pcd", "truncated: 12 of 14")
    (tmp_path / "comp2.pcd").write_bytes(comp + struct.pack("<II", 2, 12) + bytes([0x20, 0x05]))
    _fails(tmp_path / "comp2.pcd", "corrupt binary_compressed data: back reference outside")
    (tmp_path / "comp3.pcd").write_bytes(comp + struct.pack("<II", 13, 16) + bytes([11]) + b"\0" * 12)
    _fails(tmp_path / "comp3.pcd", "holds 16 bytes, 1 points need 12")
    (tmp_path / "size.pcd").write_text(pcd.replace("SIZE 4 4 4", "SIZE 4 4") + "DATA ascii\n1 2 3\n")
    _fails(tmp_path / "size.pcd", "SIZE has 2 entries for 3 FIELDS", line=3)
    (tmp_path / "key.pcd").write_text("COLOR red\n" + pcd + "DATA ascii\n1 2 3\n")
    _fails(tmp_path / "key.pcd", "unknown PCD header entry", line=1)
    (tmp_path / "row.pcd").write_text(pcd + "DATA ascii\n1 2 3 4\n")
    _fails(tmp_path / "row.pcd", "expected 3 values, found 4", line=10)
    (tmp_path / "f2.pcd").write_text(pcd.replace("SIZE 4 4 4", "SIZE 2 4 4") + "DATA ascii\n1 2 3\n")
    _fails(tmp_path / "f2.pcd", "unsupported PCD field type F2", line=4)


def test_lazy_scans_check_sizes_up_front(tmp_path):
    pts, inten, _ = _cloud(10)
    write_points(tmp_path / "a.bin", pts, inten)
    write_points(tmp_path / "b.ply", pts)
    scans = LazyScans([tmp_path / "a.bin", tmp_path / "b.ply"])
    assert len(scans) == 2 and np.array_equal(scans[-1].points, pts) and scans[1].intensity is None
    assert scans[0] is scans[0] and len(scans[0:2]) == 2
    with pytest.raises(IndexError):
        scans[2]
    (tmp_path / "c.bin").write_bytes(b"\0" * 17)
    with pytest.raises(FactError, match="multiple of 16"):
        LazyScans([tmp_path / "a.bin", tmp_path / "c.bin"])
