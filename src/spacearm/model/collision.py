"""Clearances of a free-floating robot: its links against each other and against obstacles.

The geometry is the URDF's: each link's ``<collision>`` elements, or, for a link that has none,
its ``<visual>`` elements (with a note); meshes are read by coal (through Pinocchio's
``buildGeomFromUrdfString``) and replaced by their convex hulls, so that every distance is a
signed distance (GJK, and EPA in contact) with witness points. User obstacles
(:class:`Obstacle`: box, sphere or cylinder) are fixed in the world (inertial) frame or in the
base frame (they move with the satellite). Distances come from coal 3 (``pin`` 4.1 ships it).

Pairs checked (:attr:`CollisionModel.pairs`): every pair of robot geometries except those on
the same body, on adjacent bodies (parent and child of one moving joint) and those already in
contact at ``q0`` (base at rest at the origin, every run's start); every robot geometry against
every obstacle (and base obstacles against world obstacles; an obstacle that touches the robot
at ``q0`` is refused); less the pairs the scenario names (``robot.ignore_collisions``). Each
pair has a margin: the model's (``planner.collision_margin_mm``), or half its distance at
``q0`` for a pair that starts closer than the margin (the robot's own design puts it there).

Signed distance ``d = n . (p_B - p_A)`` with ``n`` the unit normal from A to B and ``p_A``,
``p_B`` the witness points (world). Its first-order change under a change of the joint
angles ``dq`` and a rotation ``dphi`` of the whole system about its (fixed) centre of mass
(the zero-momentum motion of docs/optimal.md: a point X of the robot moves by
``dp_X = -[p_X - r_g]x dphi + (J_X - J_g) dq``, ``J_X`` its world Jacobian with the base
fixed, ``J_g`` the CoM's; a world obstacle's point does not move) is
``dd = n . (dp_B - dp_A)``: :meth:`CollisionWorkspace.evaluate` returns both rows.
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from spacearm.errors import InputError
from spacearm.inputs import text_default

__all__ = ["FRAMES", "SHAPES", "CollisionModel", "CollisionWorkspace", "Contact", "Obstacle",
           "Pair", "arm_reach", "default_margin", "segment_distances"]

#: obstacle shapes and the frames they are fixed in
SHAPES = ("box", "sphere", "cylinder")
FRAMES = ("world", "base")
#: the default margin is this fraction of the arm's reach (:func:`arm_reach`)
MARGIN_FRACTION = 0.01
#: a pair this close at ``q0`` (m) is in contact there and not checked
CONTACT_AT_START_M = 1e-6
_WORLD, _BASE, _ARM = 0, 1, 2  # what a geometry moves with


def arm_reach(robot) -> float:
    """The arm's reach (m): the lengths of the chain's links (joint origin to joint origin)
    plus the end-effector point's offset from the last joint; with several end-effectors the
    longest of their chains (from the base to each)."""
    m = robot.model
    if len(robot.ee_frame_ids) == 1:
        total = sum(float(np.linalg.norm(m.jointPlacements[j].translation))
                    for j in range(3, m.njoints))
        return total + float(np.linalg.norm(robot.ee_point_in_joint))
    return max(sum(float(np.linalg.norm(m.jointPlacements[j].translation))
                   for j in m.supports[pj] if m.parents[j] >= 2) + float(np.linalg.norm(pt))
               for pj, pt in zip(robot.ee_parent_joints, robot.ee_points_in_joint, strict=True))


def default_margin(robot) -> float:
    """``planner.collision_margin_mm``'s default (m): 1 % of the arm's reach
    (:func:`arm_reach`; zhou2017 2.61 m -> 26 mm)."""
    return MARGIN_FRACTION * arm_reach(robot)


def _rpy_matrix(rpy) -> np.ndarray:
    return pin.rpy.rpyToMatrix(*[float(v) for v in rpy])


@dataclass(frozen=True)
class Obstacle:
    """A user obstacle (SI): ``shape`` box (``size_m``: sides along its x, y, z), sphere
    (``radius_m``) or cylinder (``radius_m``, ``length_m`` along its z); its centre at
    ``position_m`` and its axes turned by ``rpy_rad`` (R = Rz(yaw) Ry(pitch) Rx(roll)) in
    ``frame``: ``"world"`` (inertial) or ``"base"`` (the base link frame)."""

    name: str
    shape: str
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: str = text_default("obstacles.frame")
    size_m: tuple[float, float, float] | None = None
    radius_m: float | None = None
    length_m: float | None = None

    def geometry(self) -> coal.CollisionGeometry:
        if self.shape == "box":
            assert self.size_m is not None
            return coal.Box(*[float(v) for v in self.size_m])
        if self.shape == "sphere":
            return coal.Sphere(float(self.radius_m))
        if self.shape == "cylinder":
            return coal.Cylinder(float(self.radius_m), float(self.length_m))
        raise ValueError(f"unknown obstacle shape {self.shape!r}")

    def placement(self) -> pin.SE3:
        return pin.SE3(_rpy_matrix(self.rpy_rad), np.asarray(self.position_m, dtype=float))


@dataclass(frozen=True)
class Pair:
    """A pair of geometries checked: indices ``a``, ``b`` in the geometry model, the names of
    what they belong to (links or obstacles), their margin (m) and their distance at ``q0``."""

    a: int
    b: int
    name_a: str
    name_b: str
    margin_m: float
    start_m: float

    @property
    def label(self) -> str:
        return f"'{self.name_a}' and '{self.name_b}'"


@dataclass
class Contact:
    """The closest pair at one configuration: index into the model's pairs, distance (m)."""

    pair: int
    distance_m: float


def _collision_tree(robot) -> tuple[str, list[str]]:
    """The robot's URDF (its resolved, locked tree) with each link's collision geometry:
    its ``<collision>`` elements, or its ``<visual>`` ones where it has none; meshes resolved
    to files (a mesh that cannot be found is left out with a note)."""
    from spacearm.model.scene import _resolve_mesh, _search_roots

    root = ET.fromstring(robot.display_urdf_text)
    notes: list[str] = []
    search = [Path(robot.urdf_path).parent] if robot.urdf_path else []
    roots = _search_roots(search)  # the directories a mesh may resolve into (as drawn)
    from_visual: list[str] = []
    missing: list[str] = []
    for lk in root.findall("link"):
        cols = lk.findall("collision")
        vis = lk.findall("visual")
        if not cols and vis:
            from_visual.append(lk.get("name", "?"))
            for v in vis:
                c = copy.deepcopy(v)
                c.tag = "collision"
                for mat in c.findall("material"):
                    c.remove(mat)
                lk.append(c)
        for v in vis:
            lk.remove(v)
        for c in lk.findall("collision"):
            g = c.find("geometry")
            mesh = None if g is None else g.find("mesh")
            if mesh is None:
                continue
            fn = mesh.get("filename", "")
            path = _resolve_mesh(fn, search, roots)
            if path is None:
                missing.append(f"'{lk.get('name')}' ({fn})")
                lk.remove(c)
            else:
                mesh.set("filename", str(path.resolve()))
    if from_visual:
        notes.append("collision geometry: no <collision> on " + ", ".join(
            f"'{n}'" for n in from_visual) + ": their <visual> geometry is used")
    if missing:
        notes.append("collision geometry: mesh files not found, left out: "
                     + ", ".join(missing))
    return ET.tostring(root, encoding="unicode"), notes


class CollisionModel:
    """The robot's collision geometry and obstacles, the pairs checked and their margins.

    Immutable after construction; per-thread scratch: :meth:`workspace`. ``margin_m`` None:
    :func:`default_margin`. ``ignore``: pairs of names (links or obstacles) not checked; a
    name that is neither is an :class:`~spacearm.errors.InputError` naming ``where``."""

    def __init__(self, robot, obstacles=(), ignore=(), margin_m: float | None = None,
                 where: str = "") -> None:
        self.robot = robot
        self.model = robot.model
        self.obstacles = tuple(obstacles)
        self.margin_m = float(default_margin(robot) if margin_m is None else margin_m)
        self.notes: list[str] = []
        text, notes = _collision_tree(robot)
        self.notes += notes
        try:
            gm = pin.buildGeomFromUrdfString(robot.model, text, pin.COLLISION)
        except Exception as exc:  # a geometry coal cannot read
            raise InputError(f"{where or robot.source}: cannot read the collision geometry "
                             f"({' '.join(str(exc).split())})") from None
        hulls = []
        for go in gm.geometryObjects:
            geo = go.geometry
            if isinstance(geo, coal.BVHModelBase):
                geo.buildConvexRepresentation(False)
                go.geometry = geo.convex
                hulls.append(go.name)
        if hulls:
            self.notes.append(f"collision geometry: {len(hulls)} mesh(es) checked as their "
                              "convex hulls")
        frames = robot.model.frames
        self.owner: list[str] = [frames[go.parentFrame].name for go in gm.geometryObjects]
        self.moves: list[int] = [_BASE if go.parentJoint == 1 else _ARM
                                 for go in gm.geometryObjects]
        self.n_robot = len(self.owner)
        for ob in self.obstacles:
            joint = 0 if ob.frame == "world" else 1
            frame = 0 if joint == 0 else robot.model.getFrameId(robot.base_link,
                                                                 pin.FrameType.BODY)
            go = pin.GeometryObject(f"obstacle:{ob.name}", joint, frame, ob.placement(),
                                    ob.geometry())
            gm.addGeometryObject(go)
            self.owner.append(ob.name)
            self.moves.append(_WORLD if joint == 0 else _BASE)
        self.gmodel = gm
        self._geometries = [go.geometry for go in gm.geometryObjects]
        self.joint_of = [int(go.parentJoint) for go in gm.geometryObjects]
        # bounding capsules (geometry frame): segment ends and radius (the broad phase)
        self._cap_a = np.zeros((gm.ngeoms, 3))
        self._cap_b = np.zeros((gm.ngeoms, 3))
        self._cap_r = np.zeros(gm.ngeoms)
        for i, go in enumerate(gm.geometryObjects):
            self._cap_a[i], self._cap_b[i], self._cap_r[i] = _bounding_capsule(go.geometry)
        self.pairs: tuple[Pair, ...] = ()
        self._select_pairs(ignore, where or robot.source)

    # -- pairs ----------------------------------------------------------------------------
    def _candidates(self) -> tuple[list[tuple[int, int]], int]:
        """Every pair that may change its distance, less same-body and adjacent ones."""
        parents = self.model.parents
        out, adjacent = [], 0
        G = len(self.owner)
        for a in range(G):
            for b in range(a + 1, G):
                ma, mb = self.moves[a], self.moves[b]
                ra, rb = a >= self.n_robot, b >= self.n_robot
                if ra and rb and (ma == mb):  # two obstacles fixed in the same frame
                    continue
                ja, jb = self.joint_of[a], self.joint_of[b]
                if not ra and not rb:
                    if ja == jb:
                        continue  # the same body
                    if parents[ja] == jb or parents[jb] == ja:
                        adjacent += 1
                        continue
                elif ja == jb:  # a base obstacle and the satellite body
                    continue
                out.append((a, b))
        return out, adjacent

    def _select_pairs(self, ignore, where: str) -> None:
        names = set(self.owner) | set(self.robot.model.names) | {
            f.name for f in self.robot.model.frames}
        ign = set()
        for pair in ignore:
            a, b = pair
            for nm in (a, b):
                if nm not in names:
                    raise InputError(f"{where}: robot.ignore_collisions: '{nm}' is neither a "
                                     "link of the robot nor an obstacle")
            ign.add(frozenset((a, b)))
        cand, adjacent = self._candidates()
        kept, ignored = [], 0
        for a, b in cand:
            if frozenset((self.owner[a], self.owner[b])) in ign:
                ignored += 1
                continue
            kept.append((a, b))
        gm = self.gmodel
        for a, b in kept:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        ws = CollisionWorkspace(self, _pairs=[(a, b) for a, b in kept])
        ws.set_configuration(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                             np.asarray(self.robot.q0, dtype=float))
        d0 = ws.exact(np.arange(len(kept)))[0]
        pairs, touching, close = [], [], []
        for k, (a, b) in enumerate(kept):
            na, nb = self.owner[a], self.owner[b]
            if d0[k] <= CONTACT_AT_START_M:
                if a >= self.n_robot or b >= self.n_robot:
                    raise InputError(f"{where}: obstacle '{self.owner[max(a, b)]}' touches or "
                                     f"intersects '{self.owner[min(a, b)]}' at the start "
                                     f"(signed distance {d0[k] * 1e3:.3g} mm at q0): move it "
                                     "off the robot")
                touching.append(f"'{na}'-'{nb}'")
                continue
            m = self.margin_m
            if d0[k] < m:
                close.append(f"'{na}'-'{nb}' ({d0[k] * 1e3:.3g} mm)")
                m = 0.5 * float(d0[k])
            pairs.append(Pair(a, b, na, nb, m, float(d0[k])))
        self.pairs = tuple(pairs)
        gm.removeAllCollisionPairs()
        for p in self.pairs:
            gm.addCollisionPair(pin.CollisionPair(p.a, p.b))
        self._pa = np.array([p.a for p in self.pairs], dtype=int)
        self._pb = np.array([p.b for p in self.pairs], dtype=int)
        self.margins = np.array([p.margin_m for p in self.pairs])
        excluded = [f"{adjacent} adjacent"] if adjacent else []
        if touching:
            excluded.append("in contact at q0: " + ", ".join(touching))
        if ignored:
            excluded.append(f"{ignored} named in robot.ignore_collisions")
        if excluded and self.n_robot:
            self.notes.append("collision pairs not checked: " + "; ".join(excluded))
        if close:
            self.notes.append(f"collision pairs closer than the margin "
                              f"{self.margin_m * 1e3:.3g} mm at q0 keep half their start "
                              "distance: " + ", ".join(close))

    # -- use ------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.pairs)

    @property
    def has_world_obstacles(self) -> bool:
        return any(m == _WORLD for m in self.moves)

    def workspace(self) -> CollisionWorkspace:
        return CollisionWorkspace(self)

    def describe(self) -> dict:
        """JSON-ready: the margin, the pairs and the notes (for a sidecar)."""
        return {"margin_mm": self.margin_m * 1e3, "pairs": len(self.pairs),
                "geometries": len(self.owner),
                "obstacles": [o.name for o in self.obstacles], "notes": list(self.notes)}


class CollisionWorkspace:
    """Scratch of one thread: Pinocchio data, geometry data, the configuration set last.

    Everything is computed in the base frame (the robot with its base at the identity, the
    world obstacles placed relative to the base), where distances are the world's; the base
    pose set last turns witness points and normals into world axes where needed."""

    def __init__(self, cm: CollisionModel, _pairs=None) -> None:
        self.cm = cm
        self.model = cm.model
        self.data = cm.model.createData()
        self.gdata = pin.GeometryData(cm.gmodel)
        self._qpin = pin.neutral(cm.model)
        pairs = cm.pairs if _pairs is None else _pairs
        if _pairs is None:
            self._pa, self._pb = cm._pa, cm._pb
        else:
            self._pa = np.array([a for a, _ in pairs], dtype=int)
            self._pb = np.array([b for _, b in pairs], dtype=int)
        self.n_pairs = len(self._pa)
        self._req = coal.DistanceRequest()
        self._req.enable_signed_distance = True
        # distances to 1e-9 m (their gradients from the witness points to ~1e-6); EPA's
        # penetration depth to 1e-6 m (tighter, it fails to converge on some cylinder pairs)
        self._req.gjk_tolerance = 1e-9
        self._req.epa_tolerance = 1e-6
        self._req.epa_max_iterations = 128
        self._req_loose = coal.DistanceRequest()
        self._req_loose.enable_signed_distance = True
        self._req_loose.gjk_tolerance = 1e-6
        self._req_loose.epa_tolerance = 1e-4
        self._req_loose.epa_max_iterations = 1000
        self._res = coal.DistanceResult()
        #: per pair, from its last :meth:`exact`: witness points and normal (base frame)
        self.witness_a = np.zeros((self.n_pairs, 3))
        self.witness_b = np.zeros((self.n_pairs, 3))
        self.normal = np.zeros((self.n_pairs, 3))
        self._world = [i for i, mv in enumerate(cm.moves) if mv == _WORLD]
        self._obs_world = {i: cm.gmodel.geometryObjects[i].placement for i in self._world}
        self.R = np.eye(3)
        self.p = np.zeros(3)
        self.com = np.zeros(3)
        self._jac_ready = False

    def set_configuration(self, base_pos, base_quat_wxyz, q) -> None:
        """The robot at base pose (world, m; scalar-first quaternion) and joint angles (rad)."""
        from spacearm.maths.attitude import quat_to_matrix

        self._set(np.asarray(q, dtype=float), quat_to_matrix(np.asarray(base_quat_wxyz)),
                  np.asarray(base_pos, dtype=float))

    def set_zero_momentum(self, q, R: np.ndarray, r_g: np.ndarray) -> None:
        """The robot at joint angles ``q`` with base attitude ``R`` (world from base) and its
        system CoM at ``r_g`` (world, m): the base position follows."""
        self._set(np.asarray(q, dtype=float), R, None, r_g)

    def _set(self, q, R, base_pos, r_g=None) -> None:
        qp = self._qpin
        qp[7:] = q
        com = pin.centerOfMass(self.model, self.data, qp, False)  # with the kinematics
        self.com[:] = com
        if base_pos is None:
            base_pos = r_g - R @ com
        self.R[:] = R
        self.p[:] = base_pos
        pin.updateGeometryPlacements(self.model, self.data, self.cm.gmodel, self.gdata)
        if self._world:
            inv = pin.SE3(R, self.p).inverse()
            omg = self.gdata.oMg
            for i in self._world:
                omg[i] = inv * self._obs_world[i]
        self._jac_ready = False

    def capsules(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding capsules' segment ends at the configuration (world; geometries x 3)."""
        cm = self.cm
        H = np.array([M.homogeneous for M in self.gdata.oMg])
        R, t = H[:, :3, :3], H[:, :3, 3]
        return (np.einsum("gij,gj->gi", R, cm._cap_a) + t,
                np.einsum("gij,gj->gi", R, cm._cap_b) + t)

    def bounds(self, A: np.ndarray, B: np.ndarray, which: np.ndarray | None = None
               ) -> np.ndarray:
        """Lower bounds of the pairs' distances (m; ``which``, default all) from capsule ends
        ``A``, ``B`` (``(..., geometries, 3)``: any leading dimensions, e.g. path points)."""
        pa, pb = (self._pa, self._pb) if which is None else (self._pa[which], self._pb[which])
        r = self.cm._cap_r
        return (segment_distances(A[..., pa, :], B[..., pa, :], A[..., pb, :], B[..., pb, :])
                - r[pa] - r[pb])

    def lower_bounds(self, which: np.ndarray | None = None) -> np.ndarray:
        """Per pair (of ``which``, default all), the distance of the bounding capsules at the
        configuration (m): a lower bound of the distance."""
        A, B = self.capsules()
        return self.bounds(A, B, which)

    def exact(self, which: np.ndarray, witness: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (m) of the pairs ``which`` (indices), with (``witness``) their
        witness points and normals stored in :attr:`witness_a`, :attr:`witness_b`,
        :attr:`normal` (base frame)."""
        geo, omg = self.cm._geometries, self.gdata.oMg
        req, res = self._req, self._res
        out = np.empty(len(which))
        pa, pb = self._pa.tolist(), self._pb.tolist()
        for i, k in enumerate(which.tolist() if isinstance(which, np.ndarray) else which):
            a, b = pa[k], pb[k]
            res.clear()
            out[i] = coal.distance(geo[a], omg[a], geo[b], omg[b], req, res)
            if not abs(out[i]) < 1e100:  # EPA did not converge: again, looser
                res.clear()
                out[i] = coal.distance(geo[a], omg[a], geo[b], omg[b], self._req_loose, res)
                if not abs(out[i]) < 1e100:  # still not: the capsules' (a lower bound)
                    out[i] = float(self.lower_bounds(np.array([k]))[0])
                    self.witness_a[k] = self.witness_b[k] = self.normal[k] = 0.0
                    continue
            if not witness:
                continue
            self.witness_a[k] = res.getNearestPoint1()
            self.witness_b[k] = res.getNearestPoint2()
            self.normal[k] = res.normal
        return out, self.witness_a[which], self.witness_b[which]

    def distances(self, cutoff=math.inf, which: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """The pairs' distances (m; ``which``: indices, default all): exact where the
        bounding capsules are closer than ``cutoff`` (a number or one per pair), else their
        lower bound. Returns (distances, exact mask)."""
        lb = self.lower_bounds(which)
        exact = lb < cutoff
        d = lb.copy()
        idx = np.flatnonzero(exact)
        if len(idx):
            d[idx] = self.exact(idx if which is None else np.asarray(which)[idx])[0]
        return d, exact

    def closest(self) -> Contact | None:
        """The pair closest to its margin (smallest ``d - margin``), exact."""
        if not self.n_pairs:
            return None
        lb = self.lower_bounds()
        m = self.cm.margins
        order = np.argsort(lb - m)
        best, best_k = math.inf, -1
        for k in order:
            if lb[k] - m[k] >= best:
                break
            d = float(self.exact(np.array([k]))[0][0])
            if d - m[k] < best:
                best, best_k = d - m[k], int(k)
        return Contact(best_k, best + float(m[best_k]))

    def rows(self, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For the pairs ``which`` (their :meth:`exact` just computed), the rows of their
        distance's change per joint angle (n, m/rad) and per system rotation about the CoM
        (3, world rotation vector; module doc)."""
        model, data = self.model, self.data
        if not self._jac_ready:
            pin.computeJointJacobians(model, data, self._qpin)
            Jg = pin.jacobianCenterOfMass(model, data, False)
            self._Jg = Jg[:, 6:].copy()
            self._J: dict[int, np.ndarray] = {}
            self._jac_ready = True
        cm = self.cm
        n = model.nv - 6
        rq = np.zeros((len(which), n))
        rphi = np.zeros((len(which), 3))
        for i, k in enumerate(which):
            nrm = self.normal[k]
            for sign, g, p in ((1.0, int(self._pb[k]), self.witness_b[k]),
                               (-1.0, int(self._pa[k]), self.witness_a[k])):
                mv = cm.moves[g]
                if mv == _WORLD:
                    continue
                # dp = dphi x r + (J_p - J_g) dq, r = p - r_g: n . (dphi x r) = (r x n) . dphi
                rphi[i] += sign * np.cross(p - self.com, nrm)
                Jp = -self._Jg
                if mv == _ARM:
                    j = cm.joint_of[g]
                    J = self._J.get(j)
                    if J is None:
                        J = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)
                        self._J[j] = J
                    o = data.oMi[j].translation
                    Jp = J[0:3, 6:] - _skew(p - o) @ J[3:6, 6:] - self._Jg
                rq[i] += sign * (nrm @ Jp)
        # base frame -> world: a rotation vector turns with the base
        return rq, rphi @ self.R.T


def _bounding_capsule(geo) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule (segment ends, radius; the geometry's frame) that contains ``geo``."""
    z = np.zeros(3)
    if isinstance(geo, coal.Sphere):
        return z, z, float(geo.radius)
    if isinstance(geo, coal.Cylinder | coal.Capsule):
        h = np.array([0.0, 0.0, float(geo.halfLength)])
        return -h, h, float(geo.radius)
    if isinstance(geo, coal.Box):
        c, half = z, np.asarray(geo.halfSide, dtype=float)
    else:  # a convex hull or anything else: its local bounding box
        geo.computeLocalAABB()
        box = geo.aabb_local
        lo, hi = np.asarray(box.min_, dtype=float), np.asarray(box.max_, dtype=float)
        c, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    k = int(np.argmax(half))
    e = np.zeros(3)
    e[k] = half[k]
    rest = np.delete(half, k)
    r = float(np.hypot(*rest))
    # the box's ends lie within r of the segment's ends: shorten it by nothing (conservative)
    return c - e, c + e, r


def segment_distances(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
                      ) -> np.ndarray:
    """Distances between the segments ``[a0, a1]`` and ``[b0, b1]`` (``(..., 3)`` each),
    vectorised: the closest points of two segments (Ericson, Real-Time Collision Detection,
    5.1.9), with points (zero-length segments) handled."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...a,...a->...", d1, d1)
    e = np.einsum("...a,...a->...", d2, d2)
    f = np.einsum("...a,...a->...", d2, r)
    c = np.einsum("...a,...a->...", d1, r)
    b = np.einsum("...a,...a->...", d1, d2)
    tiny = 1e-18
    ga, ge = a > tiny, e > tiny
    sa, se = np.where(ga, a, 1.0), np.where(ge, e, 1.0)
    denom = a * e - b * b
    gd = denom > tiny * np.maximum(a * e, tiny)
    s = np.where(gd, np.clip((b * f - c * e) / np.where(gd, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / se
    s = np.where(t < 0.0, np.clip(-c / sa, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / sa, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments (points): a point against a segment, or two points
    s = np.where(ga, np.where(ge, s, np.clip(-c / sa, 0.0, 1.0)), 0.0)
    t = np.where(ge, np.where(ga, t, np.clip(f / se, 0.0, 1.0)), 0.0)
    diff = r + s[..., None] * d1 - t[..., None] * d2
    return np.sqrt(np.einsum("...a,...a->...", diff, diff))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
