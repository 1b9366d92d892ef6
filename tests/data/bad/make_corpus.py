#!/usr/bin/env python3
"""Writes the bad-input corpus next to this script. Each file is broken in one way that a user
could meet; tests/app/bad_input_test.sh checks that `resectar info` rejects each one with a
one-line message naming it, exit code 1, no crash, no hang and nothing written. Re-run after
editing: python3 make_corpus.py"""
import json
import os
import struct
import zlib
import gzip

here = os.path.dirname(os.path.abspath(__file__))


def write(name, data):
    path = os.path.join(here, name)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def stl_binary(tris, header=b"corpus"):
    out = header.ljust(80, b" ") + struct.pack("<I", len(tris))
    for t in tris:
        out += struct.pack("<3f", 0, 0, 1)
        for v in t:
            out += struct.pack("<3f", *v)
        out += b"\0\0"
    return out


tet = [((0, 0, 0), (0, 1, 0), (1, 0, 0)), ((0, 0, 0), (1, 0, 0), (0, 0, 1)),
       ((0, 0, 0), (0, 0, 1), (0, 1, 0)), ((1, 0, 0), (0, 1, 0), (0, 0, 1))]

# Surfaces
write("empty.stl", b"")
write("truncated_binary.stl", stl_binary(tet * 10)[:-17])
write("count_too_large.stl", stl_binary(tet)[:80] + struct.pack("<I", 0x7fffffff) + stl_binary(tet)[84:])
write("nan_vertex.stl", stl_binary([((0, 0, 0), (float("nan"), 1, 0), (1, 0, 0))] + tet[1:]))
write("inf_vertex.stl", stl_binary([((0, 0, 0), (float("inf"), 1, 0), (1, 0, 0))] + tet[1:]))
write("garbage.stl", bytes((i * 7919) % 256 for i in range(60)))
write("ascii_truncated.stl", "solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0")
write("empty.ply", b"")
ply_head = ("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n"
            "property float y\nproperty float z\nelement face {f}\n"
            "property list uchar int vertex_indices\nend_header\n")
verts = b"".join(struct.pack("<3f", *v) for v in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)])
faces = b"".join(struct.pack("<B3i", 3, *f) for f in [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)])
write("truncated_binary.ply", ply_head.format(n=4, f=4).encode() + verts + faces[:-5])
write("vertex_count_too_large.ply", ply_head.format(n=10**9, f=4).encode() + verts + faces)
write("face_index_out_of_range.ply", ply_head.format(n=4, f=1).encode() + verts +
      struct.pack("<B3i", 3, 0, 1, 99))
write("nan_vertex.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
      "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n")
write("huge_list.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
      "property float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n"
      "0 0 0\n1 0 0\n0 1 0\n4000000000 0 1 2\n")
write("garbage.ply", b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
write("no_faces.obj", "v 0 0 0\nv 1 0 0\n")
write("bad_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 40\n")
write("garbage.vtp", "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\"><PolyData><Piece")
write("garbage.vtk", "# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 99 float\n1 2\n")
# Point cloud
write("empty_cloud.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
      "property float y\nproperty float z\nend_header\n")
# Label volumes
hdr = bytearray(352)
struct.pack_into("<i", hdr, 0, 348)
struct.pack_into("<8h", hdr, 40, 3, 4, 4, 4, 1, 1, 1, 1)
struct.pack_into("<hh", hdr, 70, 2, 8)
struct.pack_into("<8f", hdr, 76, 1, 1, 1, 1, 1, 1, 1, 1)
struct.pack_into("<f", hdr, 108, 352)
hdr[344:348] = b"n+1\0"
write("truncated.nii", bytes(hdr) + bytes(10))
write("short_header.nii", bytes(hdr[:200]))
bad_magic = bytearray(hdr)
bad_magic[344:348] = b"abc\0"
write("bad_magic.nii", bytes(bad_magic) + bytes(64))
huge = bytearray(hdr)
struct.pack_into("<8h", huge, 40, 3, 32767, 32767, 32767, 1, 1, 1, 1)
write("impossible_size.nii.gz", gzip.compress(bytes(huge) + bytes(64), mtime=0))
write("corrupt.nii.gz", b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\x03" + bytes(range(40)))
zero_spacing = bytearray(hdr)
struct.pack_into("<8f", zero_spacing, 76, 1, 0, 1, 1, 1, 1, 1, 1)
write("zero_spacing.nii", bytes(zero_spacing) + bytes(64))
write("missing_sizes.nrrd", "NRRD0004\ntype: uchar\ndimension: 3\nencoding: raw\n\n")
write("truncated.nrrd", "NRRD0004\ntype: short\ndimension: 3\nsizes: 10 10 10\nencoding: raw\n\nabc")
write("corrupt_gzip.nrrd", b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n\n"
      + b"\x1f\x8b\x08\x00nonsense")
write("missing_data_file.mhd", "ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\n"
      "ElementType = MET_UCHAR\nElementDataFile = not_there.raw\n")
write("bad_dims.mha", "ObjectType = Image\nNDims = 2\nDimSize = 2 2\nElementType = MET_UCHAR\n"
      "ElementDataFile = LOCAL\n" + "\0" * 4)
# Tetrahedral meshes
write("truncated.msh", "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4\n1 0 0 0\n2 1 0 0\n")
write("version4.msh", "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
write("undefined_node.msh", "$NOD\n1\n1 0 0 0\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 4\n$ENDELM\n")
write("garbage.vtu", "<VTKFile type=\"UnstructuredGrid\"><Unstr")
# Calibration
write("missing_matrix.yml", "%YAML:1.0\nimage_width: 640\nimage_height: 480\n")
write("nan_matrix.yml", "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
      "  rows: 3\n  cols: 3\n  dt: d\n  data: [.nan, 0, 320, 0, 500, 240, 0, 0, 1]\n")
write("not_yaml.yml", "{{{{ this is not : yaml")
# COLMAP binary with impossible counts
os.makedirs(os.path.join(here, "colmap_impossible"), exist_ok=True)
write("colmap_impossible/cameras.bin", struct.pack("<Q", 1) + struct.pack("<IiQQ", 1, 1, 640, 480)
      + struct.pack("<4d", 500, 500, 320, 240))
write("colmap_impossible/images.bin", struct.pack("<Q", 2**62))
write("colmap_impossible/points3D.bin", struct.pack("<Q", 0))
write("colmap_bad_model/cameras.bin", struct.pack("<Q", 1) + struct.pack("<IiQQ", 1, 99, 640, 480))
write("colmap_bad_model/images.bin", struct.pack("<Q", 0))
write("colmap_bad_model/points3D.bin", struct.pack("<Q", 0))
# Video
write("garbage.mp4", bytes((i * 31) % 251 for i in range(5000)))
write("empty.avi", b"")
# Cases
good = {"schema_version": 1, "units": "mm",
        "preop": {"organ": "preop/organ.stl", "tumours": [{"name": "T1", "surface": "preop/t.stl"}]},
        "calibration": "calibration/camera.yml"}


def case(name, manifest):
    write(name + "/case.json", manifest if isinstance(manifest, str) else json.dumps(manifest, indent=1))


m = dict(good)
del m["schema_version"]
case("case_missing_version", m)
m = dict(good, units="m")
case("case_wrong_units", m)
m = dict(good, calibration=5)
case("case_wrong_type", m)
m = dict(good, calibration="../../../etc/passwd")
case("case_path_outside", m)
m = dict(good, calibration="/etc/hostname")
case("case_absolute_path", m)
case("case_missing_files", good)
case("case_invalid_json", "{\"schema_version\": 1, \"units\": ")
