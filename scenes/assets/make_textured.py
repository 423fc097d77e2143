"""Write the textured example assets of scenes/assets: a checker texture, an OBJ with its MTL library,
and a GLB with a base-colour texture.

    python3 scenes/assets/make_textured.py

Made here, for torchflow's tests and docs, under the project's licence (LICENSE). Every file is a 1 m
square tile in its x-y plane (z = 0, front face towards +z, texture coordinates 0 … 1 across it):

- `textured_checker.png`: 32 × 32 texels, four quadrants of 16 × 16 texels in the sRGB colours of
  `CHECKER` (row 0 of the PNG is its top: v = 1).
- `textured.obj` + `textured.mtl`: two tiles side by side, x in [0, 1] with material "checker"
  (`Kd 1 1 1`, `map_Kd textured_checker.png`) and x in [1, 2] with material "paint" (`Kd` = `PAINT_KD`,
  no texture): two materials, per face.
- `textured.glb`: one tile, x in [0, 1], with a glTF material "checker" whose baseColorTexture is the
  checker (embedded) and baseColorFactor `GLB_FACTOR`; written in glTF's axes (the tile in glTF's z-x
  plane, facing +Y up), which torchflow reads as this x-y tile facing +z.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CHECKER = {  # quadrant (row from the top, column from the left) -> sRGB 8-bit colour
    (0, 0): (200, 50, 30),
    (0, 1): (30, 160, 90),
    (1, 0): (40, 60, 220),
    (1, 1): (230, 230, 230),
}
PAINT_KD = (0.6, 0.1, 0.05)
GLB_FACTOR = (1.0, 0.8, 0.6, 1.0)  # exact in 8 bits (255, 204, 153), as trimesh stores it


def checker() -> np.ndarray:
    """(32, 32, 3) uint8, row 0 the top."""
    image = np.zeros((32, 32, 3), np.uint8)
    for (row, col), colour in CHECKER.items():
        image[16 * row : 16 * row + 16, 16 * col : 16 * col + 16] = colour
    return image


def write_obj(folder: Path) -> None:
    (folder / "textured.mtl").write_text(
        "# made by scenes/assets/make_textured.py\n"
        "newmtl checker\nKd 1 1 1\nmap_Kd textured_checker.png\n\n"
        f"newmtl paint\nKd {PAINT_KD[0]} {PAINT_KD[1]} {PAINT_KD[2]}\n"
    )
    (folder / "textured.obj").write_text(
        "# made by scenes/assets/make_textured.py: two 1 m tiles, z = 0, facing +z\n"
        "mtllib textured.mtl\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "usemtl checker\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
        "usemtl paint\nf 2/1 5/2 6/3\nf 2/1 6/3 3/4\n"
    )


def write_glb(folder: Path) -> None:
    import trimesh
    from PIL import Image

    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = verts[:, :2].copy()  # trimesh's uv: v up (it flips v into glTF's on export)
    verts = verts[:, [1, 2, 0]]  # in glTF's axes (+Y up, +Z front): torchflow reads (x, y, z) = (z, x, y)
    material = trimesh.visual.material.PBRMaterial(
        name="checker", baseColorTexture=Image.fromarray(checker()), baseColorFactor=GLB_FACTOR
    )
    mesh = trimesh.Trimesh(verts, faces, visual=trimesh.visual.TextureVisuals(uv=uv, material=material),
                           process=False)  # fmt: skip
    (folder / "textured.glb").write_bytes(mesh.export(file_type="glb"))


def main(folder: Path = HERE) -> None:
    from torchflow.io import write_png

    write_png(folder / "textured_checker.png", checker())
    write_obj(folder)
    write_glb(folder)


if __name__ == "__main__":
    main()
