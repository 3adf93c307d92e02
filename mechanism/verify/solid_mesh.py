"""One limb as a 3D solid: its geometry and second-order tetrahedral mesh (gmsh), and the mesh
as CalculiX input (`mechanism.verify.solid` solves it and compares it with the beam model).

The solid (`limb_solid_mesh`, gmsh's OpenCASCADE kernel): the limb along its local x axis,

    boss | hinge (r_f, l_f) | strut (r_s, l_s) | hinge (r_f, l_f) | boss
   -b    0                 l_f              L - l_f              L    L + b

with L = 2 l_f + l_s and a fillet of radius rho at each of the four shoulders (hinge to strut,
hinge to boss), inside the hinge's length: l_f is measured between shoulder faces, each fillet
runs from its shoulder onto the hinge over rho. The bosses (radius `BOSS_RADIUS`, length
`BOSS_LENGTH`, in strut radii; the hinge's material) stand for the carriage and the platform
the hinges are clamped in; their outer end faces are rigid bodies (`*RIGID BODY`) on reference
nodes at x = 0 and x = L, where the beam model clamps the hinge ends, so that both models' end
reactions are the same wrench about the same points. The hinges, their bosses and a collar
(`COLLAR`) beyond each strut-side shoulder are one material (`Design.hinge_material`), the
strut another (`Design.strut_material`), bonded (shared nodes). Second-order tetrahedra
(CalculiX C3D10): `size_fillet` on the fillets, growing to `size_hinge` in the hinge shafts and
to `size_strut` in the strut and the bosses.

Units: mm. Needs gmsh (the Python package, the `solid` extra) to mesh; importing this module
does not.
"""

import os
import time
from typing import NamedTuple

import numpy as np

from ..design import Design


BOSS_LENGTH = 1.0
"""Length b of the clamp bosses at the limb's ends, in strut radii (4 mm on the chosen design):
the rigid clamp face lies r_s from the hinge's shoulder, where the hinge's stress field has long
decayed (it decays within about a hinge diameter, 1.5 mm)."""

BOSS_RADIUS = 2.0
"""Radius of the clamp bosses, in strut radii: blocks, like the carriage and the platform they
stand for, whose own compliance is small: both bosses together add 2 b / (E_f pi (2 r_s)^2)
= 0.2 % to the beam model's axial compliance of the limb, 2e-5 of a hinge's bending compliance
(the chosen design)."""

FILLET_SIZE = 0.25
"""Default element size on the fillets, in fillet radii (where that is finer than `size_hinge`):
about 6 quadratic elements along the fillet's quarter arc."""

COLLAR = 1.0
"""Thickness c of the hinge's collar, in hinge radii: the hinge material runs this far beyond each
strut-side shoulder, where it is bonded to the strut. A bond on the shoulder plane itself would
meet the fillet where the fillet is tangent to that plane, a wedge of zero angle that no mesh of
valid tetrahedra fills. The collars put 2 c of hinge material (E 130 GPa on the chosen design)
where the beam model has strut material (70 GPa): 0.9 % less of the strut's axial compliance,
0.1 % of the limb's, less in bending (the chosen design)."""

FILLET_GRADING = 3.0
"""The element size grows from `size_fillet` on the fillets to the strut's over this many
`size_hinge` from them (linearly; the hinge zones cap it at `size_hinge`)."""

TOE_ZONE = 0.5
"""On a fillet wider than the hinge (rho > r_f), the elements within this many hinge radii of
its toe (the circle where it meets the shaft, where its peak lies) are `size_fillet` r_f / rho:
the stress field there varies over r_f. On the chosen design at rho = 1 mm, the limb's Kt read
1.099 with `size_fillet` rho / 8 and no such zone, 1.128 at rho / 12; with it, 1.138 and 1.145
(46 000 and 100 000 elements)."""

HINGE_MATERIAL, STRUT_MATERIAL = "HINGE", "STRUT"
"""The CalculiX element sets (and materials) of the hinges' and the strut's elements."""


class SolidMesh(NamedTuple):
    """A second-order tetrahedral mesh of one limb (local frame, mm; see the module docstring).

    Attributes:
        nodes: (n, 3) node coordinates, mm; node k has CalculiX number k + 1.
        elements: (m, 10) node indices (0-based) of each C3D10 in CalculiX's order.
        strut: (m,) bool, True for the strut's elements (strut material), False for the hinges'
            and bosses' (hinge material).
        ends: (clamped face nodes at x = -b, at x = L + b), index arrays (0-based).
        clamps: (2,) x of the clamps' reference nodes: 0 and L, mm.
        junctions: (4,) x of the shoulders: 0, l_f, L - l_f, L, mm (none for a cylinder).
        boss_length: b, mm.
        fillet_radius, size_hinge, size_fillet, size_strut: rho and the element sizes, mm.
        seconds: Wall-clock time of the geometry and the meshing, s.
    """

    nodes: np.ndarray
    elements: np.ndarray
    strut: np.ndarray
    ends: tuple
    clamps: np.ndarray
    junctions: np.ndarray
    boss_length: float
    fillet_radius: float
    size_hinge: float
    size_fillet: float
    size_strut: float
    seconds: float


# gmsh's 10-node tetrahedron numbers its edge nodes (0-1, 1-2, 2-0, 3-0, 3-2, 3-1), CalculiX's
# C3D10 (Abaqus') (0-1, 1-2, 2-0, 0-3, 1-3, 2-3): the last two swap.
_GMSH_TO_C3D10 = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 8])
_C3D10_EDGES = np.array([[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]])

_GMSH_OPTIONS = (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                 ("Mesh.MeshSizeFromCurvature", 0), ("Mesh.ElementOrder", 2),
                 ("Mesh.Optimize", 1), ("Mesh.OptimizeNetgen", 1), ("Mesh.HighOrderOptimize", 0),
                 ("General.NumThreads", 1), ("Mesh.RandomFactor", 1e-9))
"""gmsh's settings: sizes from the fields only, second order (edge nodes on the geometry),
tetrahedra optimised for quality (gmsh's and Netgen's optimisers: without Netgen's, the nodal
stresses on the fillets scattered by 5 % between the two shoulders that carry the same section
forces, measured at rho / 12; with it, by 0.7 %)."""


def check_fillet(design: Design, fillet_radius: float) -> float:
    """The fillet radius rho (mm) as a float, or ValueError naming it: rho >= 0 (0: sharp
    shoulders, whose stress is singular, so that no mesh converges it), below the step
    r_s - r_f from hinge to strut, and 2 rho below l_f (a hinge's two fillets must not meet)."""
    rho = float(fillet_radius)
    step = float(design.strut_radius - design.hinge_radius)
    if not np.isfinite(rho) or rho < 0.0:
        raise ValueError(f"fillet_radius must be >= 0 mm, got {rho}")
    if rho >= step:
        raise ValueError(f"fillet_radius ({rho} mm) must be smaller than the step from hinge to "
                         f"strut, r_s - r_f = {step:.4g} mm")
    if 2.0 * rho >= float(design.hinge_length):
        raise ValueError(f"fillet_radius ({rho} mm): a hinge's two fillets overlap (2 rho >= "
                         f"l_f = {float(design.hinge_length):.4g} mm)")
    return rho


def _check_size(name, value):
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive element size (mm), got {value}")
    return value


class _Gmsh:
    """A gmsh model of its own for the `with` block (gmsh started and stopped where this
    process had not started it)."""

    def __enter__(self):
        import gmsh

        self.gmsh = gmsh
        self.own = not gmsh.isInitialized()
        if self.own:
            gmsh.initialize(readConfigFiles=False, interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        self.name = f"hexaflex_solid_{os.getpid()}_{time.perf_counter_ns()}"
        gmsh.model.add(self.name)
        return gmsh

    def __exit__(self, *exc):
        gmsh = self.gmsh
        if self.name in gmsh.model.list():
            gmsh.model.setCurrent(self.name)
            gmsh.model.remove()
        if self.own:
            gmsh.finalize()
        return False


def _faces_at(gmsh, x, radius, tol):
    """The plane faces at x (within `tol`, mm) of a body of `radius` about the x axis."""
    return gmsh.model.getEntitiesInBoundingBox(x - tol, -radius - tol, -radius - tol, x + tol,
                                               radius + tol, radius + tol, 2)


def _mesh_and_read(gmsh, strut_volumes, end_faces):
    """Meshes the current model (`_GMSH_OPTIONS`, the background field already set) and reads
    it back: (nodes (n, 3), elements (m, 10) in CalculiX's order, strut mask (m,), end face
    nodes), renumbered over the tetrahedra's nodes and checked (`_check_tetrahedra`)."""
    for option, value in _GMSH_OPTIONS:
        gmsh.option.setNumber(option, value)
    gmsh.model.mesh.generate(3)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    nodes = coords.reshape(-1, 3).astype(np.float64)
    elements, strut = [], []
    for _, tag in gmsh.model.getEntities(3):
        types, _, connectivity = gmsh.model.mesh.getElements(3, tag)
        if list(types) != [11]:
            raise RuntimeError(f"gmsh: volume {tag} holds element types {list(types)}, not "
                               "10-node tetrahedra only")
        conn = index[np.asarray(connectivity[0], dtype=np.int64).reshape(-1, 10)]
        elements.append(conn[:, _GMSH_TO_C3D10])
        strut.append(np.full(len(conn), tag in strut_volumes))
    ends = [np.unique(index[gmsh.model.mesh.getNodes(2, face, includeBoundary=True)[0]
                            .astype(np.int64)]) for face in end_faces]
    elements = np.concatenate(elements)
    used = np.unique(elements)
    if len(used) != len(nodes):  # gmsh's geometry nodes that no tetrahedron uses
        renumber = np.full(len(nodes), -1, dtype=np.int64)
        renumber[used] = np.arange(len(used))
        nodes, elements = nodes[used], renumber[elements]
        ends = [renumber[e] for e in ends]
    _check_tetrahedra(nodes, elements)
    return nodes, elements, np.concatenate(strut), tuple(ends)


def limb_solid_mesh(design: Design, fillet_radius: float, size_hinge: float, size_strut: float,
                    path=None, size_fillet: float = None) -> SolidMesh:
    """One limb of `design` as a solid, meshed into second-order tetrahedra by gmsh.

    Args:
        design: The mechanism (radii, lengths, materials; mm).
        fillet_radius: rho, mm, at all four shoulders (`check_fillet`); 0 leaves them sharp.
        size_hinge: Element size in the hinge shafts, mm.
        size_strut: Element size in the strut and the bosses, mm.
        path: Where given, the mesh is also written there as a CalculiX input (`mesh_inp`).
        size_fillet: Element size on the fillets, mm (default: the smaller of `size_hinge`
            and `FILLET_SIZE` rho; `size_hinge` where rho = 0, then on the shoulder edges);
            finer at the toes of fillets wider than the hinge (`TOE_ZONE`).

    Returns:
        `SolidMesh`. Raises ValueError on an invalid fillet or size, RuntimeError where gmsh
        fails.
    """
    rho = check_fillet(design, fillet_radius)
    size_hinge = _check_size("size_hinge", size_hinge)
    size_strut = _check_size("size_strut", size_strut)
    if size_fillet is None:
        size_fillet = min(size_hinge, FILLET_SIZE * rho) if rho > 0 else size_hinge
    size_fillet = _check_size("size_fillet", size_fillet)
    rf, lf = float(design.hinge_radius), float(design.hinge_length)
    rs, ls = float(design.strut_radius), float(design.strut_length)
    b, rb = BOSS_LENGTH * rs, BOSS_RADIUS * rs
    length = 2 * lf + ls
    junctions = np.array([0.0, lf, lf + ls, length])
    tol = 1e-6 * length

    t0 = time.perf_counter()
    with _Gmsh() as gmsh:
        occ = gmsh.model.occ
        pieces = [occ.addCylinder(-b, 0, 0, b, 0, 0, rb), occ.addCylinder(0, 0, 0, lf, 0, 0, rf),
                  occ.addCylinder(lf, 0, 0, ls, 0, 0, rs),
                  occ.addCylinder(lf + ls, 0, 0, lf, 0, 0, rf),
                  occ.addCylinder(length, 0, 0, b, 0, 0, rb)]
        fused, _ = occ.fuse([(3, pieces[0])], [(3, p) for p in pieces[1:]])
        occ.synchronize()
        if len(fused) != 1:
            raise RuntimeError(f"gmsh: the limb's cylinders fused into {len(fused)} volumes")
        volume = fused[0][1]

        def shoulder_edges():
            edges = []
            for x in junctions:
                found = gmsh.model.getEntitiesInBoundingBox(x - tol, -rf - tol, -rf - tol,
                                                            x + tol, rf + tol, rf + tol, 1)
                edges += [tag for _, tag in found]
            if len(edges) != 4:
                raise RuntimeError(f"gmsh: found {len(edges)} shoulder edges, not 4")
            return edges

        if rho > 0:
            filleted = occ.fillet([volume], shoulder_edges(), [rho])
            occ.synchronize()
            if len(filleted) != 1:
                raise RuntimeError("gmsh: the fillets failed")
            volume = filleted[0][1]
        # the strut: its own volume (material), from a collar's thickness beyond each shoulder
        collar = COLLAR * rf
        box = occ.addBox(lf + collar, -2 * rb, -2 * rb, ls - 2 * collar, 4 * rb, 4 * rb)
        occ.fragment([(3, volume)], [(3, box)])
        occ.synchronize()
        for dim, tag in gmsh.model.getEntities(3):
            if gmsh.model.getBoundingBox(dim, tag)[4] > 1.5 * rb:  # the box's remainder
                occ.remove([(dim, tag)], recursive=True)
        occ.synchronize()
        volumes = [tag for _, tag in gmsh.model.getEntities(3)]
        if len(volumes) != 3:
            raise RuntimeError(f"gmsh: the limb split into {len(volumes)} volumes, not 3")
        strut_volumes = [tag for tag in volumes
                         if lf < np.mean(gmsh.model.getBoundingBox(3, tag)[0::3]) < length - lf]

        # sizes: fine on the fillets (the shoulder edges where sharp), hinge size around the
        # hinges, strut size elsewhere
        fields = gmsh.model.mesh.field
        distance = fields.add("Distance")
        if rho > 0:
            fillets = [tag for _, tag in gmsh.model.getEntities(2)
                       if gmsh.model.getType(2, tag) not in ("Plane", "Cylinder")]
            if len(fillets) != 4:
                raise RuntimeError(f"gmsh: found {len(fillets)} fillet surfaces, not 4")
            fields.setNumbers(distance, "SurfacesList", fillets)
        else:
            fields.setNumbers(distance, "CurvesList", shoulder_edges())
        fields.setNumber(distance, "Sampling", 100)
        near = fields.add("Threshold")
        fields.setNumber(near, "InField", distance)
        fields.setNumber(near, "SizeMin", size_fillet)
        fields.setNumber(near, "SizeMax", size_strut)
        fields.setNumber(near, "DistMin", 0.0)
        fields.setNumber(near, "DistMax", FILLET_GRADING * max(size_hinge, size_fillet))
        zones = [near]
        if rho > rf:
            # a fillet wider than the hinge: its peak lies at its toe (where it meets the
            # shaft), in a field that varies over r_f, not rho: elements r_f / rho finer there
            toes = []
            for x in (rho, lf - rho, length - lf + rho, length - rho):
                found = gmsh.model.getEntitiesInBoundingBox(x - tol, -rf - tol, -rf - tol,
                                                            x + tol, rf + tol, rf + tol, 1)
                toes += [tag for _, tag in found]
            if len(toes) != 4:
                raise RuntimeError(f"gmsh: found {len(toes)} fillet toe edges, not 4")
            toe_distance = fields.add("Distance")
            fields.setNumbers(toe_distance, "CurvesList", toes)
            fields.setNumber(toe_distance, "Sampling", 100)
            toe = fields.add("Threshold")
            fields.setNumber(toe, "InField", toe_distance)
            fields.setNumber(toe, "SizeMin", size_fillet * rf / rho)
            fields.setNumber(toe, "SizeMax", size_strut)
            fields.setNumber(toe, "DistMin", TOE_ZONE * rf)
            fields.setNumber(toe, "DistMax", TOE_ZONE * rf + FILLET_GRADING * size_hinge)
            zones.append(toe)
        for lo, hi in ((-rf - rho, lf + rf), (length - lf - rf, length + rf + rho)):
            zone = fields.add("Box")
            fields.setNumber(zone, "VIn", size_hinge)
            fields.setNumber(zone, "VOut", size_strut)
            for axis, (low, high) in (("X", (lo, hi)), ("Y", (-rf - rho, rf + rho)),
                                      ("Z", (-rf - rho, rf + rho))):
                fields.setNumber(zone, f"{axis}Min", low)
                fields.setNumber(zone, f"{axis}Max", high)
            fields.setNumber(zone, "Thickness", 2.0 * rf)
            zones.append(zone)
        smallest = fields.add("Min")
        fields.setNumbers(smallest, "FieldsList", zones)
        fields.setAsBackgroundMesh(smallest)
        faces = [_faces_at(gmsh, x, rb, tol) for x in (-b, length + b)]
        if any(len(f) != 1 for f in faces):
            raise RuntimeError("gmsh: the limb's end faces are not one plane face each")
        nodes, elements, strut, ends = _mesh_and_read(gmsh, strut_volumes,
                                                      [f[0][1] for f in faces])
    mesh = SolidMesh(nodes, elements, strut, ends, np.array([0.0, length]), junctions, b, rho,
                     size_hinge, size_fillet, size_strut, time.perf_counter() - t0)
    if path is not None:
        with open(path, "w") as f:
            f.write(mesh_inp(mesh))
    return mesh


def cylinder_solid_mesh(radius: float, length: float, size: float) -> SolidMesh:
    """A plain cylinder of `radius` and `length` (mm) along x from 0, one material (the hinge's
    in the decks), both end faces clamped to reference nodes on them, elements of `size` (mm):
    the solid's check against closed-form beam theory (its `fillet_radius` is 0, no shoulders)."""
    radius, length = _check_size("radius", radius), _check_size("length", length)
    size = _check_size("size", size)
    t0 = time.perf_counter()
    with _Gmsh() as gmsh:
        gmsh.model.occ.addCylinder(0, 0, 0, length, 0, 0, radius)
        gmsh.model.occ.synchronize()
        constant = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(constant, "F", f"{size:.12g}")
        gmsh.model.mesh.field.setAsBackgroundMesh(constant)
        tol = 1e-6 * length
        faces = [_faces_at(gmsh, x, radius, tol)[0][1] for x in (0.0, length)]
        nodes, elements, strut, ends = _mesh_and_read(gmsh, [], faces)
    return SolidMesh(nodes, elements, strut, ends, np.array([0.0, length]), np.zeros(0), 0.0,
                     0.0, size, size, size, time.perf_counter() - t0)


# The 4 integration points of C3D10, natural coordinates (xi, eta, zeta).
_GAUSS_A, _GAUSS_B = 0.1381966011250105, 0.5854101966249685
_GAUSS = np.array([[_GAUSS_A] * 3, [_GAUSS_B, _GAUSS_A, _GAUSS_A], [_GAUSS_A, _GAUSS_B, _GAUSS_A],
                   [_GAUSS_A, _GAUSS_A, _GAUSS_B]])


def _shape_gradients(point):
    """d N_k / d (xi, eta, zeta) of C3D10's 10 shape functions at a natural point, (10, 3)."""
    xi, eta, zeta = point
    bary = np.array([1.0 - xi - eta - zeta, xi, eta, zeta])
    grad = np.array([[-1.0, -1.0, -1.0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])  # dL / dxi
    out = [(4.0 * bary[i] - 1.0) * grad[i] for i in range(4)]
    out += [4.0 * (bary[i] * grad[j] + bary[j] * grad[i]) for i, j in _C3D10_EDGES]
    return np.array(out)


def _check_tetrahedra(nodes, elements):
    """RuntimeError unless every C3D10 has a positive Jacobian at its integration points (what
    CalculiX checks) and each edge node lies nearer its own edge's midpoint than any other's
    (the node order is right)."""
    x = nodes[elements]                                           # (m, 10, 3)
    for point in _GAUSS:
        det = np.linalg.det(np.einsum("mki,kj->mij", x, _shape_gradients(point)))
        if not np.all(det > 0):
            raise RuntimeError(f"{int(np.sum(det <= 0))} tetrahedra with a non-positive "
                               "Jacobian at an integration point")
    middle = 0.5 * (x[:, _C3D10_EDGES[:, 0]] + x[:, _C3D10_EDGES[:, 1]])   # (m, 6, 3)
    gap = np.linalg.norm(x[:, 4:, None, :] - middle[:, None, :, :], axis=-1)  # (m, 6, 6)
    if not np.all(np.argmin(gap, axis=2) == np.arange(6)[None, :]):
        raise RuntimeError("edge nodes nearer another edge than their own: a wrong node order")


def mesh_inp(mesh: SolidMesh) -> str:
    """The mesh as CalculiX input: *NODE (NALL), *ELEMENT C3D10 in sets HINGE and STRUT, node
    sets END0 (x = -b) and END1 (x = L + b)."""
    out = ["*NODE, NSET=NALL"]
    out += [f"{k + 1}, {x:.12g}, {y:.12g}, {z:.12g}" for k, (x, y, z) in enumerate(mesh.nodes)]
    for elset, mask in ((HINGE_MATERIAL, ~mesh.strut), (STRUT_MATERIAL, mesh.strut)):
        ids = np.flatnonzero(mask)
        if len(ids) == 0:
            continue
        out.append(f"*ELEMENT, TYPE=C3D10, ELSET={elset}")
        out += [f"{e + 1}, " + ", ".join(str(n + 1) for n in mesh.elements[e]) for e in ids]
    for k, end in enumerate(mesh.ends):
        out.append(f"*NSET, NSET=END{k}")
        ids = [str(n + 1) for n in end]
        out += [", ".join(ids[i:i + 16]) for i in range(0, len(ids), 16)]
    return "\n".join(out) + "\n"

