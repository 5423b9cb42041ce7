"""Where a viewer draws a primitive's vertices at the scene's rest state (glTF 2.0 spec 3.7.2.2 and 3.7.3):
morph targets blended by the default weights, then a skin's joints (each joint's world matrix times its inverse
bind matrix, blended by JOINTS_n / WEIGHTS_n) in place of the mesh node's own transform."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...errors import ParseError
from .document import Document, checked_index, checked_object

#: how many JOINTS_n / WEIGHTS_n sets a primitive may have (four influences each)
MAX_INFLUENCE_SETS = 8


def default_weights(gltf: Document, node: dict, mesh: dict, mesh_index: int) -> np.ndarray | None:
    """(targets,) float64 morph weights of a mesh instance: the node's, else the mesh's, else zeros; None for a
    mesh without targets (checked: every primitive has as many targets as there are weights)."""
    primitives = mesh.get("primitives", [])
    counts = {len(p.get("targets", [])) if isinstance(p, dict) and isinstance(p.get("targets", []), list) else -1
              for p in primitives if isinstance(p, dict)}
    if counts <= {0}:
        return None
    if -1 in counts or len(counts) > 1:
        raise ParseError(f"mesh {mesh_index}'s primitives have targets that are not arrays of one length; "
                         "the file is corrupt")
    targets = counts.pop()
    weights = node.get("weights", mesh.get("weights", [0.0] * targets))
    if not isinstance(weights, list) or len(weights) != targets or not all(type(w) in (int, float) for w in weights):
        raise ParseError(f"mesh {mesh_index}'s morph weights are not {targets} numbers, one a target; the file is corrupt")
    return np.asarray(weights, dtype=np.float64)


def morphed(gltf: Document, prim: dict, name: str, base: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    """(n, k) attribute `name` of a primitive, `base` plus each target's displacement of it times its weight."""
    if weights is None or not np.any(weights):
        return base
    out = base.copy()
    for weight, target in zip(weights, prim["targets"]):
        target = checked_object(target, "a morph target")
        if weight == 0 or name not in target:
            continue
        shift = gltf.accessor(target[name]).astype(np.float64)
        if shift.shape != base.shape:
            raise ParseError(f"a morph target's {name} has {shift.shape[0]} x {shift.shape[1]} values, not "
                             f"{base.shape[0]} x {base.shape[1]}; the file is corrupt")
        out += weight * shift
    return out


def skin_matrices(gltf: Document, skin_index, world_of: dict[int, np.ndarray]) -> np.ndarray:
    """(joints, 4, 4) float64: each joint's world matrix at rest times its inverse bind matrix (identity when
    the skin gives none). `world_of` holds the world matrix of every node of the scene."""
    skin = gltf.get("skins", skin_index)
    joints = skin.get("joints")
    if not isinstance(joints, list) or not joints or not all(type(j) is int for j in joints):
        raise ParseError(f"skin {skin_index}'s joints are not a list of node indices; the file is corrupt")
    missing = [j for j in joints if j not in world_of]
    if missing:
        raise ParseError(f"skin {skin_index}'s joint {missing[0]} is not a node of the scene; the file is corrupt")
    world = np.stack([world_of[j] for j in joints])
    if "inverseBindMatrices" not in skin:
        return world
    raw = gltf.accessor(checked_index(skin["inverseBindMatrices"], f"skin {skin_index}'s inverseBindMatrices"))
    if raw.shape != (len(joints), 16):
        raise ParseError(f"skin {skin_index}'s inverseBindMatrices are not {len(joints)} MAT4; the file is corrupt")
    inverse_bind = raw.astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    return world @ inverse_bind


def skinned(read: Callable[[str], np.ndarray], attrs: dict, positions: np.ndarray,
            matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) positions moved by the skin, and (n,) bool: where the blended transform mirrors (its winding
    turns). `read` gives a vertex attribute by name (n, k) as float64. The weights of a vertex are scaled to add
    up to 1 (one weight of 1 on its first joint where they add up to 0), as three.js does with weights that
    do not."""
    n = len(positions)
    joints, weights = [], []
    for s in range(MAX_INFLUENCE_SETS):
        if f"JOINTS_{s}" not in attrs:
            break
        if f"WEIGHTS_{s}" not in attrs:
            raise ParseError(f"a skinned primitive has JOINTS_{s} but no WEIGHTS_{s}; the file is corrupt")
        j, w = read(f"JOINTS_{s}"), read(f"WEIGHTS_{s}")
        if j.shape != (n, 4) or w.shape != (n, 4):
            raise ParseError(f"JOINTS_{s} / WEIGHTS_{s} are not {n} VEC4; the file is corrupt")
        if not (np.all(j >= 0) and np.all(j < len(matrices)) and np.all(j == np.floor(j))):
            raise ParseError(f"JOINTS_{s} names a joint that a skin of {len(matrices)} does not have; the file is corrupt")
        joints.append(j.astype(np.int64))
        weights.append(w)
    joint, weight = np.concatenate(joints, axis=1), np.concatenate(weights, axis=1)
    if not np.isfinite(weight).all():
        raise ParseError("a skin weight is not a finite number; the file is corrupt")
    total = weight.sum(axis=1)
    weight[total == 0, 0], total[total == 0] = 1.0, 1.0
    weight /= total[:, None]
    blended = np.zeros((n, 3, 4))
    for k in range(joint.shape[1]):
        blended += weight[:, k, None, None] * matrices[joint[:, k], :3, :]
    moved = np.einsum("nij,nj->ni", blended[:, :, :3], positions) + blended[:, :, 3]
    return moved, np.linalg.det(blended[:, :, :3]) < 0
