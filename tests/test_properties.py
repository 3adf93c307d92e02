"""Property-based tests (hypothesis): design files, the optimiser's parametrisation, rotations,
rigid IK/FK, the hypervolume and the JSON the library writes, over random inputs.

Each property is a law that holds independently of the code's numbers: a map and its inverse
compose to the identity (files, logit and sigmoid, exp and log, IK and FK), a rotation matrix is
orthonormal with determinant 1 and equals the one built from a unit quaternion, the hypervolume
is the area of a union of boxes (counted cell by cell here). Examples are bounded and drawn
deterministically (`derandomize=True`), so CI sees the same examples on every run; no example
database is written.
"""

import dataclasses
import json
import math
import os
import pathlib
import tempfile
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings, strategies as st

import mechanism as mech
from mechanism import geometry, maps, pytree, rotation
from mechanism.core.units import DEG
from mechanism.design import N_LIMBS, design_margins
from optimize import optimizer, pareto
from optimize.parametrization import BOUNDS, PER_LIMB, Parametrization


def _settings(n, shrink=True):
    # shrink=False where an example costs a tenth of a second: a failure is then reported as
    # found (shrinking it took 5 minutes, measured), not minimised.
    phases = [Phase.explicit, Phase.generate, *([Phase.shrink] if shrink else [])]
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    phases=phases, suppress_health_check=[HealthCheck.too_slow])


def _floats(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def _vectors(low, high, n=N_LIMBS):
    return st.lists(_floats(low, high), min_size=n, max_size=n).map(np.asarray)


def _bits_equal(a, b):
    """The same pytree structure and every leaf the same float64 bits (-0.0 differs from 0.0)."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(
        np.asarray(x, np.float64).tobytes() == np.asarray(y, np.float64).tobytes()
        for x, y in zip(la, lb, strict=True))


def _scratch():
    # A RAM-backed folder where there is one: a file written to /tmp costs 6 ms here, to
    # /dev/shm 0.1 ms (measured), and these tests write a few thousand.
    return tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None)


# --- 1. Design files -----------------------------------------------------------------------

@st.composite
def valid_designs(draw):
    """Designs inside the validity rules that `Design` states (`design_margins` > 0): sizes far
    from the paper's, any slider direction, tilts up to 86 deg, meshes, materials with and
    without a yield strength. The strut length is drawn above what the limbs need to reach
    (rule `reach`), so that no example is filtered out for it."""
    base = mech.paper_design(draw(st.sampled_from("ab")))
    hinge_radius = draw(_floats(0.05, 3.0))
    f = dict(
        platform_radius=draw(_floats(1.0, 60.0)), base_radius=draw(_floats(5.0, 150.0)),
        alpha=draw(_floats(1e-3, 120 * DEG - 1e-3)),
        platform_offsets=draw(_vectors(-0.5, 0.5)), slider_angles=draw(_vectors(-7.0, 7.0)),
        slider_tilts=draw(_vectors(-1.5, 1.5)), hinge_radius=hinge_radius,
        strut_radius=hinge_radius + draw(_floats(1e-3, 5.0)),
        hinge_length=draw(_floats(0.1, 30.0)), stroke_min=draw(_floats(-20.0, 20.0)),
        extension_min=draw(_floats(-0.1, 0.1)))
    f["stroke_max"] = f["stroke_min"] + draw(_floats(1e-3, 20.0))
    f["extension_max"] = f["extension_min"] + draw(_floats(1e-4, 0.1))
    probe = types.SimpleNamespace(**{**vars(base), **f, "strut_length": 0.0})
    need = max(0.0, -float(design_margins(probe, np)["reach"]))
    f["strut_length"] = need + draw(_floats(1e-2, 300.0))
    for part in ("hinge", "strut"):
        strength = draw(st.one_of(st.just(math.inf), _floats(1.0, 5000.0)))
        density = draw(st.one_of(st.just(math.nan), _floats(1e-10, 1e-7)))   # t/mm^3
        f[f"{part}_material"] = mech.Material(draw(_floats(1e3, 5e5)), draw(_floats(-0.99, 0.49)),
                                              strength, density)
    return dataclasses.replace(base, **f, elements_per_hinge=draw(st.integers(1, 6)),
                               elements_per_strut=draw(st.integers(1, 6)))


@_settings(40)
@given(design=valid_designs())
def test_design_file_round_trip_is_bit_for_bit(design):
    # Law: load_design is save_design's inverse on every valid design (the format's promise,
    # mechanism/design_file.py: angles written so that they convert back to the same radians).
    with _scratch() as folder:
        path = mech.save_design(design, pathlib.Path(folder) / "d.json")
        assert _bits_equal(mech.load_design(path), design)


_WRONG_TYPES = ["5", True, None, [1.0, 2.0], {"x": 1.0}, [[0.0] * 6]]
_NON_FINITE = ["NaN", "Infinity", "-Infinity", "1e999", "-1e999", "1" + "0" * 400]
_BAD_UNITS = ["m", "in", "", "MPa", "deg", "rad", "mm", "1", "kg/m3", 1, None, ["mm"],
              {"unit": "mm"}]
_VERSIONS = [6, 0, 2.5, True, False, "5", None, [5], {"version": 5}]


class _Token:
    """A raw JSON number token (NaN, 1e999, a 401-digit integer) placed in the file's text."""

    def __init__(self, text):
        self.text = text


def _dumps(data):
    """json.dumps with the `_Token`s written as they are (json.dumps cannot make these)."""
    tokens = {}

    def default(value):
        key = f"__token_{len(tokens)}__"
        tokens[key] = value.text
        return key

    text = json.dumps(data, default=default)
    for key, token in tokens.items():
        text = text.replace(json.dumps(key), token)
    return text


def _corruptions(draw):
    """Every kind of corruption at every field it applies to, each with a bad value drawn:
    (edit of the parsed file, the field that the error must name, dotted for a material's)."""
    fmt = mech.design_file
    leaves = [(n,) for n in fmt.FIELDS] + [(m, k) for m in fmt.MATERIALS for k in fmt.MATERIAL_KEYS]

    def units_read(where):   # the units `load_design` accepts: the field's own, rad for an angle,
        # t/mm^3 for a density
        unit = fmt.MATERIAL_KEYS[where[1]] if len(where) == 2 else fmt.FIELDS[where[0]][0]
        return {"deg": ["deg", "rad"], "kg/m^3": ["kg/m^3", "t/mm^3"]}.get(unit, [unit])

    def entry(data, where):
        return data[where[0]] if len(where) == 1 else data[where[0]][where[1]]

    def edit(where, action):
        def apply(data):
            action(data, where)
        return apply, ".".join(where)

    def set_value(value):
        return lambda data, where: entry(data, where).update(value=value)

    def negative(data, where):
        value = entry(data, where)["value"]
        entry(data, where)["value"] = -abs(value or 1.0)   # null (no yield strength): -1

    out = [edit((n,), lambda d, w: d.pop(w[0])) for n in ("hexaflex_design", *fmt.FIELDS,
                                                            *fmt.MATERIALS)]
    out += [edit((m, k), lambda d, w: d[w[0]].pop(w[1])) for m in fmt.MATERIALS
            for k in fmt.MATERIAL_KEYS]
    for place in ((), *[(m,) for m in fmt.MATERIALS]):
        name = draw(st.sampled_from(["colour", "mass", "z", "Hinge_radius"]))
        out.append((lambda d, place=place, name=name: (d[place[0]] if place else d).update(
            {name: {"value": 1.0, "unit": "mm"}}), name))
    for where in leaves:
        wrong = [v for v in _WRONG_TYPES
                 if not (v is None and where[-1] in ("yield_strength", "density"))]
        out.append(edit(where, set_value(draw(st.sampled_from(wrong)))))   # null: none given
        # a 401-digit integer overflows a float, but is an integer (as element counts are)
        tokens = _NON_FINITE[:-1] if fmt.FIELDS.get(where[0], ("", ()))[1] is None else \
            _NON_FINITE
        out.append(edit(where, set_value(_Token(draw(st.sampled_from(tokens))))))
        unit = draw(st.sampled_from([u for u in _BAD_UNITS if u not in units_read(where)]))
        out.append(edit(where, lambda d, w, unit=unit: entry(d, w).update(unit=unit)))
    for name in (*fmt.FIELDS, *fmt.MATERIALS):
        out.append(edit((name,), lambda d, w, v=draw(st.sampled_from(_WRONG_TYPES)):
                        d.update({w[0]: v})))
    for name in (n for n, (_, shape) in fmt.FIELDS.items() if shape == (N_LIMBS,)):
        out.append(edit((name,), set_value([0.0] * draw(st.sampled_from([0, 1, 5, 7, 12])))))
    positive = [(n,) for n in ("platform_radius", "base_radius", "hinge_radius", "hinge_length",
                               "strut_radius", "strut_length", "platform_thickness",
                               "elements_per_hinge", "elements_per_strut")] + [
        (m, k) for m in fmt.MATERIALS for k in ("youngs_modulus", "yield_strength", "density")]
    out += [edit(where, negative) for where in positive]
    out += [edit((m, "poisson_ratio"), set_value(draw(st.sampled_from([0.5, 0.7, -1.0, -3.0]))))
            for m in fmt.MATERIALS]
    out += [edit(("hexaflex_design",), lambda d, w, v=v: d.update(hexaflex_design=v))
            for v in _VERSIONS]
    return out


@_settings(10, shrink=False)
@given(design=valid_designs(), data=st.data())
def test_corrupted_design_files_raise_value_error_naming_the_field(design, data):
    # Law (mechanism/design_file.py, `load_design`'s Raises): a file with one field dropped,
    # added, of the wrong type or length, non-finite, negative where positive is required, in
    # the wrong unit, or of another format version raises ValueError whose message names the
    # field (both parts for a material's); never another exception.
    with _scratch() as folder:
        path = mech.save_design(design, pathlib.Path(folder) / "d.json")
        text = path.read_text()
        for edit, name in _corruptions(data.draw):
            data_ = json.loads(text)
            edit(data_)
            path.write_text(_dumps(data_))
            try:
                mech.load_design(path)
            except ValueError as error:
                message = str(error).replace(str(path), "")
                assert all(part in message for part in name.split(".")), (name, message)
            else:
                pytest.fail(f"a file with {name} corrupted loaded: {_dumps(data_)}")

@_settings(25)
@given(design=valid_designs(), cut=st.floats(0.0, 1.0, exclude_max=True),
       junk=st.sampled_from([None, "}", "]", ",", "\x00", "{", '"x"', "nul", "\xff"]))
def test_truncated_design_files_raise_value_error(design, cut, junk):
    # Law: a file cut anywhere before its closing brace (a truncated write) or with trailing
    # junk is no JSON object: always ValueError, never another exception.
    with _scratch() as folder:
        path = mech.save_design(design, pathlib.Path(folder) / "d.json")
        text = path.read_text().rstrip()
        path.write_text(text[:int(cut * (len(text) - 1))] if junk is None else text + junk)
        with pytest.raises(ValueError):
            mech.load_design(path)


# --- 2. The parametrisation ----------------------------------------------------------------

@st.composite
def parametrizations(draw):
    free = draw(st.lists(st.sampled_from(list(BOUNDS)), min_size=1, unique=True))
    return Parametrization(mech.paper_design(draw(st.sampled_from("ab"))), tuple(free),
                           draw(st.sampled_from(["three_fold", "per_limb"])))


def _with_fields(design, fields):
    # A design with some fields replaced, rebuilt as JAX rebuilds pytrees (no validation: a box
    # design need not satisfy the coupled rules, as the parametrisation's docstring says).
    paths, treedef = jax.tree_util.tree_flatten_with_path(design)
    return jax.tree_util.tree_unflatten(treedef, [
        jnp.asarray(fields[p[0].name]) if len(p) == 1 and p[0].name in fields else leaf
        for p, leaf in paths])


@_settings(40)
@given(p=parametrizations(), data=st.data())
def test_parametrization_round_trips_u(p, data):
    # Law: from_design inverts to_design (logit is the inverse of the sigmoid); |u| <= 6 keeps
    # sigmoid'(u) >= 2.5e-3, so round-off in q costs at most ~1e-13 in u. Every free quantity
    # lies strictly inside its bounds (the module docstring).
    u = np.asarray(data.draw(st.lists(_floats(-6.0, 6.0), min_size=p.size, max_size=p.size)))
    design = p.to_design(u)
    np.testing.assert_allclose(p.from_design(design), u, rtol=0, atol=1e-9)
    for name, q in p.values(u).items():
        bound = p.bounds[name]
        assert np.all((np.asarray(q) > bound.low) & (np.asarray(q) < bound.high)), name


@_settings(40)
@given(p=parametrizations(), data=st.data())
def test_parametrization_round_trips_designs_in_its_box(p, data):
    # Law: to_design inverts from_design on designs whose free quantities lie inside the box
    # (three-fold symmetric where the symmetry asks it; slider angles relative to the radial
    # direction, psi, compared as directions: modulo a turn).
    def inside(name):
        bound = BOUNDS[name]
        margin = 1e-6 * (bound.high - bound.low)
        return _floats(bound.low + margin, bound.high - margin)

    base, fields = p.base, {}
    alpha = float(base.alpha)
    if "alpha" in p.free:
        alpha = fields["alpha"] = data.draw(inside("alpha"))
    for name in p.free:
        if name == "alpha":
            continue
        if name in PER_LIMB:
            width = 2 if p.symmetry == "three_fold" else N_LIMBS
            q = np.asarray(data.draw(st.lists(inside(name), min_size=width, max_size=width)))
            q = np.tile(q, N_LIMBS // width)
            if name == "slider_angles":   # psi about the radial direction, any whole turns
                turns = np.asarray(data.draw(st.lists(st.integers(-1, 1), min_size=6,
                                                      max_size=6)))
                radial = np.asarray(mech.design.attachment_angles(jnp.asarray(alpha))) + 90 * DEG
                q = radial + q + 2 * np.pi * turns
            fields[name] = q
        else:
            fields[name] = data.draw(inside(name))
    design = _with_fields(base, fields)
    back = p.to_design(p.from_design(design))
    for name in p.free:
        a, b = np.asarray(getattr(back, name)), np.asarray(getattr(design, name))
        if name == "slider_angles":   # the same direction: a - b a whole number of turns
            a, b = (a - b + np.pi) % (2 * np.pi) - np.pi, np.zeros(N_LIMBS)
        scale = BOUNDS[name].high - BOUNDS[name].low
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=name)


# --- 3. Rotations --------------------------------------------------------------------------

_exp = jax.jit(rotation.exp_so3)
_log = jax.jit(rotation.log_so3)
_euler = jax.jit(rotation.euler_to_matrix)
_from_matrix = jax.jit(rotation.matrix_to_euler)


def _quaternion_matrix(q):
    # The rotation of unit quaternion q = (w, v): R = I + 2 w [v]x + 2 [v]x^2 (e.g. Shoemake,
    # "Animating rotation with quaternion curves", SIGGRAPH 1985), built here by hand.
    w, v = q[0], q[1:]
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + 2 * w * k + 2 * k @ k


@st.composite
def rotation_vectors(draw):
    """phi = theta * axis with |phi| < pi, angles spread from 1e-9 to pi - 1e-7, near 0 and pi
    included (both sides of the series switch of `rotation`, |phi|^2 = 1e-6)."""
    axis = np.asarray(draw(st.lists(_floats(-1.0, 1.0), min_size=3, max_size=3)))
    assume(np.linalg.norm(axis) > 1e-3)
    theta = draw(st.one_of(
        _floats(1e-9, 1e-2), _floats(1e-2, np.pi - 1e-2),
        _floats(1e-7, 1e-2).map(lambda gap: np.pi - gap),
        st.sampled_from([1e-3 * (1 - 1e-9), 1e-3 * (1 + 1e-9)])))
    return theta * axis / np.linalg.norm(axis)


@_settings(100)
@given(phi=rotation_vectors())
def test_exp_is_the_quaternion_rotation_and_log_inverts_it(phi):
    # Laws: exp([phi]x) is the rotation by |phi| about phi/|phi|, the same as the unit
    # quaternion (cos(t/2), sin(t/2) axis); it is orthonormal with det 1; log(exp(phi)) = phi
    # for |phi| < pi. Near pi the axis of R is known to ~eps / sin(t) only (R - R^T ~ sin t),
    # hence the tolerance (t / sin t: 1 near 0, pi / (pi - t) near pi).
    theta = np.linalg.norm(phi)
    r = np.asarray(_exp(phi))
    q = np.concatenate([[np.cos(theta / 2)], np.sin(theta / 2) * phi / theta])
    np.testing.assert_allclose(r, _quaternion_matrix(q), rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.T @ r, np.eye(3), rtol=0, atol=1e-14)
    assert abs(np.linalg.det(r) - 1.0) < 1e-14
    np.testing.assert_allclose(np.asarray(_log(r)), phi, rtol=0,
                               atol=1e-14 * theta / np.sin(theta))


@_settings(150)
@given(q=st.lists(_floats(-1.0, 1.0), min_size=4, max_size=4).map(np.asarray),
       near=st.sampled_from([None, 0.0, np.pi]), gap=_floats(1e-8, 1e-3))
def test_exp_of_log_is_the_rotation(q, near, gap):
    # Law: exp(log(R)) = R for any rotation R of angle below pi, R built from a unit quaternion
    # (by hand, above), at random or within `gap` of 0 or pi.
    assume(np.linalg.norm(q[1:]) > 1e-3)
    q = q / np.linalg.norm(q)
    if near is not None:   # the same axis, the angle moved next to 0 or pi
        theta = gap if near == 0.0 else np.pi - gap
        axis = q[1:] / np.linalg.norm(q[1:])
        q = np.concatenate([[np.cos(theta / 2)], np.sin(theta / 2) * axis])
    r = _quaternion_matrix(q)
    theta = 2 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0]))
    assume(theta < np.pi - 1e-9)
    phi = np.asarray(_log(r))
    assert np.linalg.norm(phi) < np.pi
    np.testing.assert_allclose(np.asarray(_exp(phi)), r, rtol=0,
                               atol=1e-14 * theta / np.sin(theta))


@_settings(150)
@given(rx=_floats(-np.pi + 1e-6, np.pi - 1e-6), ry=_floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3),
       rz=_floats(-np.pi + 1e-6, np.pi - 1e-6))
def test_euler_angles_round_trip(rx, ry, rz):
    # Laws: euler_to_matrix is Rz(rz) Ry(ry) Rx(rx) (the pose convention, mechanism/rotation.py,
    # the elementary rotations written out here); matrix_to_euler inverts it for |ry| < pi/2 and
    # rx, rz in (-pi, pi). Near |ry| = pi/2 the angles are known to ~eps / cos(ry) only.
    c, s = np.cos, np.sin
    x = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    y = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    z = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    r = np.asarray(_euler(np.array([rx, ry, rz])))
    np.testing.assert_allclose(r, z @ y @ x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.T @ r, np.eye(3), rtol=0, atol=1e-14)
    assert abs(np.linalg.det(r) - 1.0) < 1e-14
    np.testing.assert_allclose(np.asarray(_from_matrix(r)), [rx, ry, rz], rtol=0,
                               atol=1e-15 / np.cos(ry) + 1e-14)


# --- 4. Rigid IK and FK --------------------------------------------------------------------

@st.composite
def nearby_designs(draw):
    """The paper's designs with every geometric quantity moved: sizes by up to 15 %, offsets
    by up to 5 deg, slider directions by up to 15 deg, tilts up to 15 deg; kept if valid."""
    base = mech.paper_design(draw(st.sampled_from("ab")))
    scale = lambda: draw(_floats(0.85, 1.15))  # noqa: E731
    f = {name: float(getattr(base, name)) * scale()
         for name in ("platform_radius", "base_radius", "hinge_length", "strut_length")}
    f["alpha"] = float(base.alpha) + draw(_floats(-10 * DEG, 10 * DEG))
    f["platform_offsets"] = np.asarray(base.platform_offsets) + draw(_vectors(-5 * DEG, 5 * DEG))
    f["slider_angles"] = np.asarray(base.slider_angles) + draw(_vectors(-15 * DEG, 15 * DEG))
    f["slider_tilts"] = draw(_vectors(-15 * DEG, 15 * DEG))
    probe = types.SimpleNamespace(**{**vars(base), **f})
    assume(all(np.all(m > 0) for m in design_margins(probe, np).values()))
    return dataclasses.replace(base, **f)


_POSES = st.lists(st.tuples(*[_floats(-3.0, 3.0)] * 3, *[_floats(-3 * DEG, 3 * DEG)] * 3),
                  min_size=8, max_size=8).map(np.asarray)


def _limb_lengths(design, inputs, poses):
    """|B_i + s_i a_i - (p + Rot M_i)| (n, 6) by hand (Rot = Rz Ry Rx, written out), from the
    design's base and platform points and slider directions (mechanism/geometry.py)."""
    base, directions = np.asarray(geometry.base_points(design)), \
        np.asarray(geometry.slider_directions(design))
    platform, height = np.asarray(geometry.platform_points(design)), \
        float(geometry.home_height(design))
    out = []
    for s_, pose in zip(inputs, poses, strict=True):
        rx, ry, rz = pose[3:]
        c, s = np.cos, np.sin
        rot = (np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
               @ np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
               @ np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]]))
        centre = np.array([pose[0], pose[1], height + pose[2]])
        out.append(np.linalg.norm(centre + platform @ rot.T - base - s_[:, None] * directions,
                                  axis=1))
    return np.asarray(out)


@_settings(25)
@given(design=nearby_designs(), poses=_POSES)
def test_rigid_fk_inverts_rigid_ik(design, poses):
    # Laws: IK's inputs close every loop (limb length L, by hand above), and FK from home
    # recovers the pose from them (the FK solution near home is unique) to 1e-9 mm / rad,
    # wherever IK is real and within the strokes. Eight poses a call: one bucket, one compile.
    inputs, real = mech.rigid_ik(design, poses)
    inputs = np.asarray(inputs)
    ok = np.all(np.asarray(real) & np.asarray(mech.within_stroke(design, inputs)), axis=1)
    assume(np.any(ok))
    fk = mech.rigid_fk(design, inputs)
    np.testing.assert_allclose(_limb_lengths(design, inputs[ok], poses[ok]),
                               float(design.limb_length), rtol=0, atol=1e-9)
    assert np.all(np.asarray(fk.converged)[ok])
    np.testing.assert_allclose(np.asarray(fk.pose)[ok], poses[ok], rtol=0, atol=1e-9)


# --- 5. The hypervolume --------------------------------------------------------------------

def _union_area(points, reference):
    """Exact area of the union of boxes [0, w] x [c, reference] (the region each point
    dominates), counted over the cells of the grid of every box edge: a cell counts where some
    box covers its centre. Independent of `pareto` (no sorting, no non-dominated filter)."""
    boxes = [(w, c) for w, c in points if np.isfinite(w) and np.isfinite(c) and w > 0
             and c < reference]
    if not boxes:
        return 0.0
    xs = np.unique([0.0] + [max(w, 0.0) for w, _ in boxes])
    ys = np.unique([reference] + [c for _, c in boxes])
    area = 0.0
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        for y0, y1 in zip(ys[:-1], ys[1:], strict=True):
            xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            if any(xm <= w and ym >= c for w, c in boxes):
                area += (x1 - x0) * (y1 - y0)
    return area


_VALUE = st.one_of(st.integers(-2, 12).map(float), _floats(-2.0, 12.0), st.just(math.nan))


@_settings(200)
@given(points=st.lists(st.tuples(_VALUE, _VALUE), min_size=0, max_size=10),
       repeat=st.integers(0, 3), reference=st.one_of(st.just(10.0), _floats(0.5, 12.0)))
def test_hypervolume_is_the_area_of_the_union_of_boxes(points, repeat, reference):
    # Law: the hypervolume of a 2-objective front is the area of the union of the boxes the
    # points dominate (brute force above); dominated and repeated points add nothing, NaN
    # points are dropped (pareto's docstrings). Integer coordinates make ties and duplicates.
    points = points + points[:repeat]
    expected = _union_area(points, reference)
    got = pareto.hypervolume(np.asarray(points).reshape(-1, 2), reference)
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # The non-dominated filter, by its definition: kept points are finite and dominated by no
    # point; every finite point left out is dominated by one; kept in increasing workspace.
    p = np.asarray(points, float).reshape(-1, 2)
    keep = pareto.non_dominated(p)
    finite = np.all(np.isfinite(p), axis=1)

    def dominated(i):
        return any(finite[j] and p[j, 0] >= p[i, 0] and p[j, 1] <= p[i, 1]
                   and (p[j, 0] > p[i, 0] or p[j, 1] < p[i, 1]) for j in range(len(p)))

    assert all(finite[i] and not dominated(i) for i in keep)
    assert all(dominated(i) for i in range(len(p)) if finite[i] and i not in keep)
    assert np.all(np.diff(p[keep, 0]) >= 0)


# --- 6. JSON the library writes ------------------------------------------------------------

_FIELD = st.one_of(_floats(-1e6, 1e6), st.just(math.nan), st.just(-0.0),
                   st.floats(allow_nan=False, allow_infinity=False))


@_settings(60)
@given(n=st.integers(2, 5), data=st.data())
def test_section_map_json_round_trips(n, data):
    # Law (maps.SectionMap.to_dict): strict JSON (no NaN tokens) that reads back, through
    # np.asarray(..., float), to the same floats bit for bit, NaN where NaN (JSON null).
    def grid(values):
        return np.asarray(data.draw(st.lists(values, min_size=n * n, max_size=n * n))
                          ).reshape(n, n)

    section = maps.SectionMap(
        data.draw(st.sampled_from(list(maps.PLANES))),
        np.asarray(data.draw(st.lists(_floats(-50, 50), min_size=n, max_size=n))),
        np.asarray(data.draw(st.lists(_floats(-50, 50), min_size=6, max_size=6))).reshape(3, 2),
        grid(st.booleans()), grid(_FIELD), grid(_FIELD), grid(_FIELD), grid(_FIELD),
        grid(st.integers(-1, 2**20)), data.draw(st.booleans()))
    back = json.loads(json.dumps(section.to_dict(), allow_nan=False))
    assert back["plane"] == section.plane and back["converged"] == section.converged
    for key, field in (("axis_mm", "axis"), ("boundary_mm", "boundary"),
                       ("hinge_stress_mpa", "hinge_stress"), ("correction_mm", "correction"),
                       ("stroke_share", "stroke_share"),
                       ("first_frequency_hz", "first_frequency")):
        read, want = np.asarray(back[key], float), getattr(section, field)
        assert np.array_equal(np.isnan(read), np.isnan(want)), key
        assert read[~np.isnan(read)].tobytes() == want[~np.isnan(want)].tobytes(), key
    assert np.array_equal(np.asarray(back["inside"]), section.inside)
    assert np.array_equal(np.asarray(back["result"]), section.result)


_NUMBER = st.one_of(st.floats(), st.integers(-2**60, 2**60))


@_settings(40)
@given(size=st.integers(1, 7), data=st.data())
def test_optimiser_checkpoint_round_trips(size, data):
    # Law: the optimiser's checkpoint (optimize/optimizer.py: `.npz` arrays and a `.json` of the
    # rest) reads back what was written: arrays bit for bit, the history's numbers, NaN and inf
    # included, the best value, the penalty and the counters.
    vector = st.lists(st.floats(), min_size=size, max_size=size).map(np.asarray)
    u, u_good, lam = data.draw(vector), data.draw(vector), data.draw(vector)
    state = (data.draw(vector), jnp.asarray(data.draw(st.integers(0, 100))),
             {"memory": data.draw(vector)})
    history = data.draw(st.lists(st.dictionaries(st.sampled_from(["f", "g", "step", "outer"]),
                                                 st.one_of(_NUMBER, st.lists(_NUMBER,
                                                                             max_size=3))),
                                 max_size=4))
    best = (data.draw(st.one_of(st.none(), vector)), data.draw(st.floats()))
    mu, counters = data.draw(st.floats(0.0, 1e9)), [data.draw(st.integers(0, 10**6)),
                                                      data.draw(st.integers(0, 10**6)),
                                                      data.draw(st.floats(0.0, 1e6))]
    with _scratch() as folder:
        stem = pathlib.Path(folder) / "run" / "point_00"
        optimizer.save_checkpoint(stem, (u, state, u_good), lam, mu, counters, history, best)
        carry, lam2, mu2, counters2, history2, best2 = optimizer.load_checkpoint(stem, state)
    assert _bits_equal(carry, (u, state, u_good)) and _bits_equal(lam2, lam)
    assert _bits_equal(mu2, mu) and counters2 == counters
    assert json.dumps(history2) == json.dumps(history)   # NaN, inf written and read as tokens
    assert (best2[0] is None) == (best[0] is None)
    assert best[0] is None or _bits_equal(best2[0], best[0])
    assert (math.isnan(best2[1]) and math.isnan(best[1])) or _bits_equal(best2[1], best[1])


_STATIC = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.text(max_size=5),
              st.floats(allow_nan=False), st.builds(mech.BeamModel, st.booleans(),
                                                    st.booleans())),
    lambda inner: st.lists(inner, max_size=3).map(tuple), max_leaves=8)


@_settings(100)
@given(aux=st.tuples(_STATIC))
def test_static_metadata_json_round_trips(aux):
    # Law: the static metadata of stored programs (mechanism/pytree.py, JSON, never pickled)
    # reads back equal and of the same types: tuples stay tuples, ints ints, bools bools, floats
    # floats (inf and -0.0 included), beam models beam models.
    back = pytree.load_static(pytree.dump_static(aux))

    def same(a, b):
        if isinstance(a, tuple):
            return type(b) is tuple and len(a) == len(b) and all(map(same, a, b))
        if isinstance(a, float):
            return type(b) is float and np.float64(a).tobytes() == np.float64(b).tobytes()
        return type(a) is type(b) and a == b

    assert same(aux, back)
