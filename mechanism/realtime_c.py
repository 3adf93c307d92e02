"""C99 source (libm only) of a fitted corrected inverse (`realtime.CorrectedIK.c_source`).

The generated `int hexaflex_cik(const double pose[6], double inputs[6])` does the arithmetic
of `realtime._evaluate`: rigid IK, the region check (status codes as `realtime.STATUS`), the
cell of the translation box, the Chebyshev tables, the basis (one rotation value times a
contiguous run of translation values per rotation part), W as six dot products over the cell's
contiguous coefficient rows, dL = G^-T W by Gaussian elimination, the rigid root with L + dL.
cos, sin and sqrt are the only libm calls (three, three, twelve per pose).
"""

import numpy as np


def _c_array(values) -> str:
    values = np.asarray(values)
    if values.ndim == 1:
        return "{" + ", ".join(repr(float(v)) if values.dtype.kind == "f" else str(int(v))
                               for v in values) + "}"
    return "{\n    " + ",\n    ".join(_c_array(v) for v in values) + "}"


def _parents(parts):
    """For graded 3-multi-indices: each one's parent index, the coordinate and power of the
    factor that makes it (entry 0, the constant, points at itself)."""
    index = {tuple(q): n for n, q in enumerate(parts)}
    parent, coord, power = [0], [0], [0]
    for q in parts[1:]:
        j = max(k for k in range(3) if q[k])
        up = list(q)
        up[j] = 0
        parent.append(index[tuple(up)])
        coord.append(j)
        power.append(q[j])
    return parent, coord, power


_C_BODY = r"""
static int hexaflex_cik_status(const double pose[6], const double s[6], int real, int covered)
{
    int k;
    for (k = 0; k < 6; k++)
        if (!isfinite(pose[k])) return 1;
    for (k = 0; k < 3; k++)
        if (fabs(pose[3 + k]) > MAX_ROTATION[k]) return 2;
    for (k = 0; k < 3; k++)
        if (pose[k] < LOWER[k] || pose[k] > UPPER[k]) return 3;
    if (!covered) return 3;
    if (!real) return 4;
    for (k = 0; k < 6; k++)
        if (s[k] < STROKE_MIN || s[k] > STROKE_MAX) return 5;
    return 0;
}

static double hexaflex_cik_root(double b, double c, int *real)
{
    double disc = b * b - c, root, large;
    if (!(disc >= 0)) { *real = 0; return -b; }
    root = sqrt(disc);
    large = b + (b >= 0 ? root : -root);
    return large == 0 ? 0.0 : -c / large;
}

static double hexaflex_cik_dot(const double *a, const double *b)
{
    /* Four partial sums: independent chains the compiler can keep in vector registers. */
    double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    int t = 0;
    for (; t + 4 <= TERMS; t += 4) {
        s0 += a[t] * b[t]; s1 += a[t + 1] * b[t + 1];
        s2 += a[t + 2] * b[t + 2]; s3 += a[t + 3] * b[t + 3];
    }
    for (; t < TERMS; t++) s0 += a[t] * b[t];
    return (s0 + s1) + (s2 + s3);
}

int hexaflex_cik(const double pose[6], double inputs[6])
{
    double cx = cos(pose[3]), cy = cos(pose[4]), cz = cos(pose[5]);
    double sx = sin(pose[3]), sy = sin(pose[4]), sz = sin(pose[5]);
    double R[3][3] = {{cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx},
                      {sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx},
                      {-sy, cy * sx, cy * cx}};
    double c[3] = {pose[0], pose[1], pose[2] + HOME_HEIGHT};
    double P[6][3], b[6], ww[6], s[6], G[6][7], T[6][DEGREE + 1], W[6], x[6];
    double TP[TRANSLATION_PARTS], RP[ROTATION_PARTS], E[TERMS];
    const double *q;
    int i, j, k, t, r, real = 1, status, cell = 0, covered = 0;
    for (i = 0; i < 6; i++) {
        double w[3];
        for (j = 0; j < 3; j++) {
            P[i][j] = c[j] + R[j][0] * PLATFORM[i][0] + R[j][1] * PLATFORM[i][1]
                      + R[j][2] * PLATFORM[i][2];
            w[j] = BASE[i][j] - P[i][j];
        }
        b[i] = DIRECTIONS[i][0] * w[0] + DIRECTIONS[i][1] * w[1] + DIRECTIONS[i][2] * w[2];
        ww[i] = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        s[i] = hexaflex_cik_root(b[i], ww[i] - LENGTHS[i] * LENGTHS[i], &real);
    }
    /* The pose scaled onto the box, then onto its cell (translations). */
    for (j = 0; j < 6; j++) x[j] = (2.0 * pose[j] - (LOWER[j] + UPPER[j])) / (UPPER[j] - LOWER[j]);
    if (x[0] >= -1 && x[0] <= 1 && x[1] >= -1 && x[1] <= 1 && x[2] >= -1 && x[2] <= 1) {
        for (j = 0; j < 3; j++) {
            int n = (int)floor((x[j] + 1.0) * (0.5 * CELLS[j]));
            n = n < 0 ? 0 : (n > CELLS[j] - 1 ? CELLS[j] - 1 : n);
            x[j] = (x[j] + 1.0) * CELLS[j] - (2.0 * n + 1.0);
            cell = cell * CELLS[j] + n;
        }
        covered = COVERED[cell];
    }
    status = hexaflex_cik_status(pose, s, real, covered);
    if (status) {
        for (i = 0; i < 6; i++) inputs[i] = NAN;
        return status;
    }
    /* The limbs' unit lines [u_i, (P_i - c) x u_i / r], stored transposed: G^T dL = W. */
    for (i = 0; i < 6; i++) {
        double u[3], arm[3], n;
        for (j = 0; j < 3; j++) u[j] = P[i][j] - (BASE[i][j] + s[i] * DIRECTIONS[i][j]);
        n = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
        for (j = 0; j < 3; j++) { u[j] /= n; arm[j] = P[i][j] - c[j]; }
        G[0][i] = u[0]; G[1][i] = u[1]; G[2][i] = u[2];
        G[3][i] = (arm[1] * u[2] - arm[2] * u[1]) / MOMENT_SCALE;
        G[4][i] = (arm[2] * u[0] - arm[0] * u[2]) / MOMENT_SCALE;
        G[5][i] = (arm[0] * u[1] - arm[1] * u[0]) / MOMENT_SCALE;
    }
    for (j = 0; j < 6; j++) {
        T[j][0] = 1.0;
        if (DEGREE > 0) T[j][1] = x[j];
        for (k = 2; k <= DEGREE; k++) T[j][k] = 2.0 * x[j] * T[j][k - 1] - T[j][k - 2];
    }
    TP[0] = 1.0;
    for (t = 1; t < TRANSLATION_PARTS; t++) TP[t] = TP[T_PARENT[t]] * T[T_COORD[t]][T_POWER[t]];
    RP[0] = 1.0;
    for (t = 1; t < ROTATION_PARTS; t++) RP[t] = RP[R_PARENT[t]] * T[3 + R_COORD[t]][R_POWER[t]];
    for (r = 0, t = 0; r < ROTATION_PARTS; r++) {
        double v = RP[r];
        for (j = 0; j < RUNS[r]; j++) E[t + j] = v * TP[j];
        t += RUNS[r];
    }
    q = COEFFICIENTS[cell][0];
    for (k = 0; k < 6; k++) W[k] = hexaflex_cik_dot(E, q + k * TERMS);
    /* dL = G^-T W by Gaussian elimination with partial pivoting on [G^T | W]. */
    for (i = 0; i < 6; i++) G[i][6] = W[i];
    for (k = 0; k < 6; k++) {
        int p = k;
        for (i = k + 1; i < 6; i++) if (fabs(G[i][k]) > fabs(G[p][k])) p = i;
        if (p != k) for (j = k; j < 7; j++) { double h = G[k][j]; G[k][j] = G[p][j]; G[p][j] = h; }
        for (i = k + 1; i < 6; i++) {
            double f = G[i][k] / G[k][k];
            for (j = k; j < 7; j++) G[i][j] -= f * G[k][j];
        }
    }
    for (k = 5; k >= 0; k--) {
        double v = G[k][6];
        for (j = k + 1; j < 6; j++) v -= G[k][j] * W[j];
        W[k] = v / G[k][k];
    }
    for (i = 0; i < 6; i++) {
        double length = LENGTHS[i] + W[i];
        inputs[i] = hexaflex_cik_root(b[i], ww[i] - length * length, &real);
    }
    return 0;
}
"""


def c_source(arrays, status) -> str:
    """The C99 source of `hexaflex_cik` for a fit's arrays (`realtime.CorrectedIK.arrays`);
    `status` the codes and their meaning (`realtime.STATUS`), written into the header."""
    exponents = arrays["exponents"].tolist()
    translation = list(dict.fromkeys(tuple(e[:3]) for e in exponents))
    rotation = list(dict.fromkeys(tuple(e[3:]) for e in exponents))
    runs = [sum(1 for e in exponents if tuple(e[3:]) == r) for r in rotation]
    at = 0
    for r, n in zip(rotation, runs, strict=True):       # the layout the C loops assume
        if [tuple(e[:3]) for e in exponents[at:at + n]] != translation[:n] or \
                any(tuple(e[3:]) != r for e in exponents[at:at + n]):
            raise ValueError("exponents are not rotation parts each with a prefix of the "
                             "translation parts (realtime._exponents)")
        at += n
    degree = int(arrays["exponents"].max()) if len(exponents) else 0
    cells = [int(v) for v in arrays["cells"]]
    coefficients = np.asarray(arrays["coefficients"])
    head = (f"/* Corrected inverse kinematics of a hexaflex 6-PSS platform, generated by\n"
            f"   mechanism.realtime ({cells[0]} x {cells[1]} x {cells[2]} cells, {len(exponents)}"
            f" terms each, degree <= {degree}). C99, libm only; reentrant.\n"
            "   int hexaflex_cik(const double pose[6], double inputs[6]): pose [x, y, z mm from\n"
            "   home, rx, ry, rz rad] -> slider inputs mm; returns 0 inside the fitted region,\n"
            "   else\n"
            "   " + "; ".join(f"{k} {v}" for k, v in status.items() if k) + "\n"
            "   (inputs then NaN). */\n"
            "#include <math.h>\n\n"
            f"#define TERMS {len(exponents)}\n"
            f"#define DEGREE {degree}\n"
            f"#define TRANSLATION_PARTS {len(translation)}\n"
            f"#define ROTATION_PARTS {len(rotation)}\n"
            f"static const double HOME_HEIGHT = {arrays['home_height']!r};   /* mm */\n"
            f"static const double MOMENT_SCALE = {arrays['moment_scale']!r};  /* mm */\n"
            f"static const double STROKE_MIN = {arrays['stroke_min']!r}, "
            f"STROKE_MAX = {arrays['stroke_max']!r};  /* mm */\n")
    tables = [("BASE[6][3]", arrays["base"], "mm"), ("DIRECTIONS[6][3]", arrays["directions"], ""),
              ("PLATFORM[6][3]", arrays["platform"], "mm"), ("LENGTHS[6]", arrays["lengths"], "mm"),
              ("MAX_ROTATION[3]", arrays["max_rotation"], "rad"),
              ("LOWER[6]", arrays["lower"], "mm, rad"), ("UPPER[6]", arrays["upper"], "mm, rad")]
    text = head + "".join(f"static const double {name} = {_c_array(v)};  /* {unit} */\n"
                          for name, v, unit in tables)
    text += (f"static const double COEFFICIENTS[{len(coefficients)}][6][TERMS] = {{\n"
             + ",\n".join(_c_array(c) for c in coefficients) + "};  /* mm */\n")
    text += f"static const int CELLS[3] = {_c_array(cells)};\n"
    text += f"static const int COVERED[{len(coefficients)}] = {_c_array(arrays['covered'])};\n"
    text += f"static const int RUNS[ROTATION_PARTS] = {_c_array(runs)};\n"
    for prefix, parts, size in (("T", translation, "TRANSLATION_PARTS"),
                                ("R", rotation, "ROTATION_PARTS")):
        for kind, values in zip(("PARENT", "COORD", "POWER"), _parents(parts), strict=True):
            text += f"static const int {prefix}_{kind}[{size}] = {_c_array(values)};\n"
    return text + _C_BODY
