"""Where the GPU engines (MJX, MuJoCo Warp) compute a model otherwise than MuJoCo C.

A body whose model uses such a feature is refused on that engine with a one-line message
naming it (:func:`refuse_gpu_gaps`), and ``auto`` falls back to the C engine for it
(:func:`fallback`).  The evidence, and a minimal model showing each gap, is in
docs/morphologies.md.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

_GPU_ENGINE_NAMES = {"mjx": "MJX", "warp": "MJWarp"}


FIXED_IN = {
    "rk4": {"mjx": (4, 1), "warp": (4, 1)},
    "capsule_frame": {"mjx": None, "warp": (4, 1)},
}
"""The mujoco-mjx release (major, minor) whose MJX or vendored MJWarp computes each feature
as MuJoCo C does (None: not yet), read from their sources: 4.1's ``rungekutta4`` adds the
RKMK correction in both, and MJWarp 4.1's ``plane_capsule`` takes the capsule's axis as
the frame's hint as ``mju_makeFrame`` does, while MJX 4.1's still falls back to world y."""


def _mjx_release() -> tuple[int, int]:
    import importlib.metadata

    try:
        v = importlib.metadata.version("mujoco-mjx")
    except importlib.metadata.PackageNotFoundError:
        return (0, 0)
    return tuple(int(x) for x in (v.split(".") + ["0"])[:2] if x.isdigit())  # type: ignore


def _has_gap(feature: str, backend: str, release: tuple[int, int] | None = None) -> bool:
    fixed = FIXED_IN[feature][backend]
    return fixed is None or (release or _mjx_release()) < fixed


def gpu_engine_gaps(m: mujoco.MjModel, backend: str, release=None) -> list[str]:
    """What of model ``m`` the GPU engine ``backend`` (``mjx``, ``warp``) of this mujoco-mjx
    (``release``: another's, ``(major, minor)``) computes otherwise than this MuJoCo C, one
    phrase each (docs/morphologies.md has the evidence).

    Before mujoco-mjx 4.1 (MJX and its vendored MJWarp), and in MJX 4.1 for the second:

    - integrate a free or ball joint's orientation with plain RK4, where MuJoCo C >= 4.0
      adds the Runge-Kutta-Munthe-Kaas correction to the stages' angular velocities;
    - give a capsule-plane contact whose capsule is steeper than 60 degrees to the plane a
      fixed first tangent (world y) where MuJoCo C uses the capsule's axis, which turns a
      pyramidal friction cone about the normal.  Where a capsule can only move in a
      vertical plane through a tangent axis (Half Cheetah, Walker2d) the pyramid is the
      same either way, and the pair is not reported.
    """
    name = _GPU_ENGINE_NAMES[backend]
    gaps = []
    quat = {int(mujoco.mjtJoint.mjJNT_FREE): "free", int(mujoco.mjtJoint.mjJNT_BALL): "ball"}
    joints = [j for j in range(m.njnt) if int(m.jnt_type[j]) in quat]
    c_version = tuple(int(x) for x in mujoco.__version__.split(".")[:2])
    rk4 = m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    if rk4 and joints and c_version >= (4, 0) and _has_gap("rk4", backend, release):
        j = joints[0]
        kind, joint = quat[int(m.jnt_type[j])], _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        gaps.append(
            f"RK4 on the {kind} joint {joint!r} "
            f"(MuJoCo C {mujoco.__version__} adds the Runge-Kutta-Munthe-Kaas correction to its "
            f"orientation, {name} does not)"
        )
    if m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and _has_gap(
        "capsule_frame", backend, release
    ):
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        pairs = [(p, c) for p, c, dim in _capsule_plane_pairs(m) if dim >= 3]
        pairs = [(p, c) for p, c in pairs if _pyramid_may_turn(m, d, p, c)]
        if pairs:
            p, c = (_name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in pairs[0])
            gaps.append(
                f"pyramidal friction cones on {len(pairs)} capsule-plane pair(s) "
                f"such as {p!r}/{c!r} "
                f"({name} orients the pyramid of a capsule steeper than 60 degrees to the plane "
                "along world y, MuJoCo C along the capsule)"
            )
    return gaps


def _name(m: mujoco.MjModel, kind, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def _capsule_plane_pairs(m: mujoco.MjModel) -> list[tuple[int, int, int]]:
    """``(plane, capsule, condim)`` of the geom pairs MuJoCo's collision may test."""
    plane, capsule = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    excluded = {
        tuple(sorted((int(s) >> 16, int(s) & 0xFFFF))) for s in m.exclude_signature[: m.nexclude]
    }
    out = []
    for i in np.flatnonzero(m.geom_type == plane):
        for j in np.flatnonzero(m.geom_type == capsule):
            bi, bj = m.body_weldid[m.geom_bodyid[i]], m.body_weldid[m.geom_bodyid[j]]
            if bi == bj or tuple(sorted((m.geom_bodyid[i], m.geom_bodyid[j]))) in excluded:
                continue
            if not (
                (m.geom_contype[i] & m.geom_conaffinity[j])
                or (m.geom_contype[j] & m.geom_conaffinity[i])
            ):
                continue
            pi, pj = m.body_weldid[m.body_parentid[bi]], m.body_weldid[m.body_parentid[bj]]
            if filter_parent and bi != 0 and bj != 0 and (pi == bj or pj == bi):
                continue
            if m.geom_priority[i] != m.geom_priority[j]:
                dim = m.geom_condim[i if m.geom_priority[i] > m.geom_priority[j] else j]
            else:
                dim = max(m.geom_condim[i], m.geom_condim[j])
            out.append((int(i), int(j), int(dim)))
    for k in range(m.npair):
        g = int(m.pair_geom1[k]), int(m.pair_geom2[k])
        if {int(m.geom_type[g[0]]), int(m.geom_type[g[1]])} == {plane, capsule}:
            p, c = g if m.geom_type[g[0]] == plane else g[::-1]
            out.append((p, c, int(m.pair_dim[k])))
    return out


def _pyramid_may_turn(m: mujoco.MjModel, d: mujoco.MjData, plane: int, cap: int) -> bool:
    """Whether MJX's and MJWarp's tangent frame of this capsule-plane pair can give another
    friction pyramid than MuJoCo C's: False only where the capsule's axis stays in a plane
    spanned by the normal and one of the fallback frame's tangents (kinematics at qpos0)."""
    if m.body_weldid[m.geom_bodyid[plane]] != 0:  # a moving plane: no static answer
        return True
    n = d.geom_xmat[plane].reshape(3, 3)[:, 2]
    fallback = np.array([0.0, 1.0, 0.0]) if -0.5 < n[1] < 0.5 else np.array([0.0, 0.0, 1.0])
    if abs(n @ fallback) > 1e-6:
        return True
    axis = d.geom_xmat[cap].reshape(3, 3)[:, 2]
    chain, b = [], int(m.geom_bodyid[cap])
    while b != 0:
        chain += range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
        b = int(m.body_parentid[b])
    for u in (fallback, np.cross(n, fallback)):  # the capsule moves in the plane normal to u
        if abs(axis @ u) > 1e-6:
            continue
        if all(
            m.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_SLIDE)
            or (
                m.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_HINGE)
                and np.linalg.norm(np.cross(d.xaxis[j], u)) < 1e-6
            )
            for j in chain
        ):
            return False
    return True


def refuse_gpu_gaps(morph, backend: str) -> None:
    """ValueError (one line) naming what of ``morph`` the GPU engine ``backend`` cannot
    compute as MuJoCo C does (:func:`gpu_engine_gaps`); nothing where it can."""
    gaps = _gaps(morph, backend) if backend in _GPU_ENGINE_NAMES else ()
    if gaps:
        raise ValueError(
            f"backend {backend!r} cannot simulate {morph.name} ({morph.xml_path}) as MuJoCo C "
            f"does: {'; '.join(gaps)}; use backend 'mujoco' (docs/morphologies.md)"
        )


def fallback(morph, backend: str, reason: str) -> tuple[str, str]:
    """``(backend, reason)`` for ``morph`` when ``auto`` chose ``backend``: the C engine where
    that GPU engine cannot simulate the body as MuJoCo C does, else unchanged."""
    gaps = _gaps(morph, backend) if backend in _GPU_ENGINE_NAMES else ()
    if not gaps:
        return backend, reason
    return (
        "mujoco",
        f"{_GPU_ENGINE_NAMES[backend]} cannot simulate {morph.name} as MuJoCo C does "
        f"({gaps[0]}): the C engine",
    )


@functools.cache
def _gaps(morph, backend: str) -> tuple[str, ...]:
    return tuple(gpu_engine_gaps(morph.model(), backend))
