"""The class map and the non-rigid map of a view, and the per-object metadata of a pair.

The class map reads the visible face's class (`SceneGeometry.face_class`, `torchflow.scene.classes`) at
every pixel centre, SKY where no surface is seen, and LANE_MARKING where a road face of the marked road
material shows a lane marking at the pixel's texture coordinates (`torchflow.scene.classes.lane_marking`).
The non-rigid map reads the visible face's `SceneGeometry.face_nonrigid` the same way (False on sky).
"""

from __future__ import annotations

import torch

from torchflow.scene.classes import SemanticClass, lane_marking
from torchflow.scene.materials import Material
from torchflow.scene.parts import PartMotion
from torchflow.scene.primitives import BOX_CORNER_SIGNS

__all__ = ["BOX_CORNER_SIGNS", "class_map", "nonrigid_map", "object_metadata"]


def class_map(view) -> torch.Tensor:
    """(H, W) int64 `SemanticClass` id at every pixel centre of a `torchflow.view.FrameView`."""
    fragments = view.fragments()
    geometry = view.geometry
    face = fragments.face_id[0].reshape(-1)
    face_class = geometry.face_class.to(view.device)
    table = torch.cat((face_class.new_full((1,), int(SemanticClass.SKY)), face_class))
    classes = table.index_select(0, face + 1)
    material = geometry.face_material.to(view.device)
    material = torch.cat((material.new_full((1,), -1), material)).index_select(0, face + 1)
    road = ((material == int(Material.ROAD)) & (classes == int(SemanticClass.ROAD))).nonzero().view(-1)
    if road.numel():
        corners = view.faces.index_select(0, face.index_select(0, road))  # N×3 vertex ids
        bary = fragments.bary[0].reshape(-1, 3).index_select(0, road).to(torch.float64)
        uv = geometry.uv.to(view.device)
        point_uv = sum(uv.index_select(0, corners[:, k]) * bary[:, k : k + 1] for k in range(3))
        marked = road[lane_marking(point_uv)]
        classes.index_fill_(0, marked, int(SemanticClass.LANE_MARKING))
    return classes.view(fragments.face_id.shape[1:])


def nonrigid_map(view) -> torch.Tensor:
    """(H, W) bool at every pixel centre of a `torchflow.view.FrameView`: True where the visible face does
    not move rigidly (`SceneGeometry.face_nonrigid`: a face of a deforming object that its deformation
    does not keep rigid), False on rigid faces and on sky."""
    face_id = view.fragments().face_id[0]
    face_nonrigid = view.geometry.face_nonrigid
    if face_nonrigid is None:
        return torch.zeros(face_id.shape, dtype=torch.bool, device=face_id.device)
    table = torch.cat((face_nonrigid.new_zeros(1), face_nonrigid)).to(face_id.device)
    return table.index_select(0, face_id.reshape(-1) + 1).view(face_id.shape)


def object_metadata(scene, frame: int, camera_T_objects: torch.Tensor, step: int = 1) -> dict:
    """Each object's id, name, class, poses at `frame` and `frame + step` and 3D box in the camera of
    `frame`.

    Args:
        scene: the scene.
        frame: the pair's first frame.
        camera_T_objects: (O, 4, 4) float64 camera_T_object of every object at `frame` (the view's).
        step: the pair's second frame is `frame + step`.

    Returns:
        {"id": (O,) int64, "name": list of O str, "class_id": (O,) int64 (the class most of the object's
        faces carry), "world_T_object": (O, 2, 4, 4) float64 at `frame` and `frame + step`, "camera_T_box":
        (O, 4, 4) float64 the box frame (the object's axes, origin at the centre of its mesh's bounding box
        in its own frame; of a deforming object, of its vertices at `frame`) in the camera of `frame`,
        "box_size": (O, 3) float64 the box's extent along those axes, "box_corners": (O, 8, 3) float64
        its corners in the camera of `frame`, in the order of `BOX_CORNER_SIGNS`}; where objects have
        moving parts (a `PartMotion`), also "part_object": (P,) int64 the index in `scene.objects` of each
        part's object, "part_name": list of P str and "object_T_part": (P, 2, 4, 4) float64 each part's
        pose on its object at `frame` and `frame + step`.
    """
    objects = scene.objects
    count = len(objects)
    centre = torch.zeros(count, 3, dtype=torch.float64)
    size = torch.zeros(count, 3, dtype=torch.float64)
    classes = torch.zeros(count, dtype=torch.int64)
    at_frame = scene.object_verts(frame)  # the packed vertices themselves when nothing deforms
    bounds = scene.geometry.vert_bounds.tolist()
    for k, obj in enumerate(objects):
        verts = obj.mesh.verts if obj.deformation is None else at_frame[bounds[k] : bounds[k + 1]]
        if verts.shape[0]:
            low, high = verts.amin(0), verts.amax(0)
            centre[k], size[k] = (low + high) / 2, high - low
        if obj.mesh.num_faces:
            classes[k] = int(torch.bincount(obj.mesh.face_class).argmax())
    camera_T_box = camera_T_objects.clone()
    camera_T_box[:, :3, 3] = torch.einsum("oij,oj->oi", camera_T_objects[:, :3, :3], centre)
    camera_T_box[:, :3, 3] += camera_T_objects[:, :3, 3]
    signs = torch.tensor(BOX_CORNER_SIGNS, dtype=torch.float64)
    offsets = signs[None] * size[:, None, :] / 2  # O×8×3 in the box frame
    corners = torch.einsum("oij,okj->oki", camera_T_box[:, :3, :3], offsets) + camera_T_box[:, None, :3, 3]
    result = {
        "id": torch.tensor([o.object_id for o in objects], dtype=torch.int64),
        "name": [o.name for o in objects],
        "class_id": classes,
        "world_T_object": torch.stack((scene.object_poses(frame), scene.object_poses(frame + step)), 1),
        "camera_T_box": camera_T_box,
        "box_size": size,
        "box_corners": corners,
    }
    moving = [(k, o.deformation) for k, o in enumerate(objects) if isinstance(o.deformation, PartMotion)]
    if moving:  # the rigid parts moving on their object (`torchflow.scene.parts.PartMotion`)
        t1, t2 = scene.time(frame), scene.time(frame + step)
        result["part_object"] = torch.tensor([k for k, d in moving for _ in d.parts], dtype=torch.int64)
        result["part_name"] = [name for _, d in moving for name in d.names]
        result["object_T_part"] = torch.cat(
            [torch.stack((d.part_poses(t1), d.part_poses(t2)), 1) for _, d in moving]
        )
    return result
