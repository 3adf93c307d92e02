"""C99 source (libm only) of a fitted corrected inverse (`realtime.CorrectedIK.c_source`).

The generated `int hexaflex_cik(const double pose[6], double inputs[6])` does the arithmetic
of `realtime._evaluate`: rigid IK, the region check (status codes as `realtime.STATUS`), the
cell of the translation box, the Chebyshev tables, W = sum over the rotation parts of their
value times the dot of their run of translation values with the cell's coefficients (in groups
of four terms updating six four-lane sums: GCC / Clang vector extensions, which compile to
SSE2 or NEON without -march and to AVX where the target has it; plain loops on other
compilers), dL = G^-T W by Gaussian elimination, the rigid root with L + dL. The region's
first checks (status 1-3) come before any arithmetic; sqrt (12 per pose) and floor (3) are the
libm calls, sin and cos (3 each) too where the region's max_rotation exceeds 0.25 rad, else a
series; the unit lines divide by the limb lengths (no norm); no divisions in the loops but the
rigid roots' twelve and the pivots' six.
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


_VECTORS = r"""
#if defined(__GNUC__) && !defined(HEXAFLEX_CIK_PLAIN)
/* Four lanes of doubles (GCC and Clang vector extensions): one AVX register where the target
   has it, two SSE2 / NEON registers where not, at any -O level and without -march. Other
   compilers, or -DHEXAFLEX_CIK_PLAIN, take plain loops. */
typedef double hexaflex_cik_v4 __attribute__((vector_size(32)));
#define HEXAFLEX_CIK_ALIGN __attribute__((aligned(32)))
#else
#define HEXAFLEX_CIK_ALIGN
#endif
"""


_C_BODY = r"""
static int hexaflex_cik_fail(int status, double inputs[6])
{
    int i;
    for (i = 0; i < 6; i++) inputs[i] = NAN;
    return status;
}

#if SERIES
/* |angle| <= 0.25 rad: Taylor series to x^11 / x^12 (remainders below 1e-17 relative), by
   multiplications with the reciprocal factorial ratios (no divisions). */
static double hexaflex_cik_sin(double x)
{
    double q = x * x;
    return x * (1 - q * (1.0 / 6) * (1 - q * (1.0 / 20) * (1 - q * (1.0 / 42)
                * (1 - q * (1.0 / 72) * (1 - q * (1.0 / 110))))));
}

static double hexaflex_cik_cos(double x)
{
    double q = x * x;
    return 1 - q * 0.5 * (1 - q * (1.0 / 12) * (1 - q * (1.0 / 30) * (1 - q * (1.0 / 56)
               * (1 - q * (1.0 / 90) * (1 - q * (1.0 / 132))))));
}
#else
#define hexaflex_cik_sin sin
#define hexaflex_cik_cos cos
#endif

static double hexaflex_cik_root(double b, double c, int *real)
{
    double disc = b * b - c, root, large;
    if (!(disc >= 0)) { *real = 0; return -b; }
    root = sqrt(disc);
    large = b + (b >= 0 ? root : -root);
    return large == 0 ? 0.0 : -c / large;
}

/* W[k] = sum_r RP[r] sum_t TP[t] C_k[r, t]: per rotation part r, its run of translation parts in
   groups of four (coefficients zero-padded to whole groups, interleaved as [group][k][lane]), so
   that one pass updates the six sums, each in four lanes (independent chains). */
static void hexaflex_cik_sums(const double *TP, const double *RP, const double (*C)[6][4],
                              double W[6])
{
    int r, g, n = 0;
#if defined(__GNUC__) && !defined(HEXAFLEX_CIK_PLAIN)
    /* Six named sums (an array of them would live in memory at -O2). */
    hexaflex_cik_v4 s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, s4 = {0}, s5 = {0}, e, v, s[6];
    int k;
    for (r = 0; r < ROTATION_PARTS; r++) {
        v = (hexaflex_cik_v4){RP[r], RP[r], RP[r], RP[r]};
        for (g = 0; g < GROUPS[r]; g++, n++) {
            const hexaflex_cik_v4 *c = (const hexaflex_cik_v4 *)C[n];
            e = v * *(const hexaflex_cik_v4 *)(TP + 4 * g);
            s0 += e * c[0]; s1 += e * c[1]; s2 += e * c[2];
            s3 += e * c[3]; s4 += e * c[4]; s5 += e * c[5];
        }
    }
    s[0] = s0; s[1] = s1; s[2] = s2; s[3] = s3; s[4] = s4; s[5] = s5;
    for (k = 0; k < 6; k++) W[k] = (s[k][0] + s[k][1]) + (s[k][2] + s[k][3]);
#else
    double s[6][4] = {{0}};
    int k, l;
    for (r = 0; r < ROTATION_PARTS; r++)
        for (g = 0; g < GROUPS[r]; g++, n++)
            for (k = 0; k < 6; k++)
                for (l = 0; l < 4; l++) s[k][l] += RP[r] * TP[4 * g + l] * C[n][k][l];
    for (k = 0; k < 6; k++) W[k] = (s[k][0] + s[k][1]) + (s[k][2] + s[k][3]);
#endif
}

int hexaflex_cik(const double pose[6], double inputs[6])
{
    double cx, cy, cz, sx, sy, sz, R[3][3], c[3];
    double P[6][3], b[6], ww[6], s[6], G[6][7], T[6][DEGREE + 1], W[6], x[6];
    double TP[4 * TRANSLATION_GROUPS] HEXAFLEX_CIK_ALIGN, RP[ROTATION_PARTS];
    int i, j, k, t, real = 1, cell = 0;
    /* The region's first checks (status 1-3, in that order), before any arithmetic. */
    for (k = 0; k < 6; k++)
        if (!isfinite(pose[k])) return hexaflex_cik_fail(1, inputs);
    for (k = 0; k < 3; k++)
        if (fabs(pose[3 + k]) > MAX_ROTATION[k]) return hexaflex_cik_fail(2, inputs);
    for (k = 0; k < 3; k++)
        if (pose[k] < LOWER[k] || pose[k] > UPPER[k]) return hexaflex_cik_fail(3, inputs);
    /* The pose scaled onto the box, then onto its cell (translations). */
    for (j = 0; j < 6; j++) x[j] = (2.0 * pose[j] - MID[j]) * INVERSE_SPAN[j];
    for (j = 0; j < 3; j++) {
        int n = (int)floor((x[j] + 1.0) * (0.5 * CELLS[j]));
        n = n < 0 ? 0 : (n > CELLS[j] - 1 ? CELLS[j] - 1 : n);
        x[j] = (x[j] + 1.0) * CELLS[j] - (2.0 * n + 1.0);
        cell = cell * CELLS[j] + n;
    }
    if (!COVERED[cell]) return hexaflex_cik_fail(3, inputs);
    cx = hexaflex_cik_cos(pose[3]); cy = hexaflex_cik_cos(pose[4]); cz = hexaflex_cik_cos(pose[5]);
    sx = hexaflex_cik_sin(pose[3]); sy = hexaflex_cik_sin(pose[4]); sz = hexaflex_cik_sin(pose[5]);
    R[0][0] = cz * cy; R[0][1] = cz * sy * sx - sz * cx; R[0][2] = cz * sy * cx + sz * sx;
    R[1][0] = sz * cy; R[1][1] = sz * sy * sx + cz * cx; R[1][2] = sz * sy * cx - cz * sx;
    R[2][0] = -sy; R[2][1] = cy * sx; R[2][2] = cy * cx;
    c[0] = pose[0]; c[1] = pose[1]; c[2] = pose[2] + HOME_HEIGHT;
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
    if (!real) return hexaflex_cik_fail(4, inputs);
    for (k = 0; k < 6; k++)
        if (s[k] < STROKE_MIN || s[k] > STROKE_MAX) return hexaflex_cik_fail(5, inputs);
    /* The limbs' unit lines [u_i, (P_i - c) x u_i / r], stored transposed: G^T dL = W. */
    for (i = 0; i < 6; i++) {
        double u[3], arm[3], n;
        for (j = 0; j < 3; j++) u[j] = P[i][j] - (BASE[i][j] + s[i] * DIRECTIONS[i][j]);
        n = INVERSE_LENGTHS[i];                     /* |u| is the limb length */
        for (j = 0; j < 3; j++) { u[j] *= n; arm[j] = P[i][j] - c[j]; }
        G[0][i] = u[0]; G[1][i] = u[1]; G[2][i] = u[2];
        G[3][i] = (arm[1] * u[2] - arm[2] * u[1]) * INVERSE_MOMENT_SCALE;
        G[4][i] = (arm[2] * u[0] - arm[0] * u[2]) * INVERSE_MOMENT_SCALE;
        G[5][i] = (arm[0] * u[1] - arm[1] * u[0]) * INVERSE_MOMENT_SCALE;
    }
    for (j = 0; j < 6; j++) {
        T[j][0] = 1.0;
        if (DEGREE > 0) T[j][1] = x[j];
        for (k = 2; k <= DEGREE; k++) T[j][k] = 2.0 * x[j] * T[j][k - 1] - T[j][k - 2];
    }
    TP[0] = 1.0;
    for (t = 1; t < TRANSLATION_PARTS; t++) TP[t] = TP[T_PARENT[t]] * T[T_COORD[t]][T_POWER[t]];
    for (; t < 4 * TRANSLATION_GROUPS; t++) TP[t] = 0.0;
    RP[0] = 1.0;
    for (t = 1; t < ROTATION_PARTS; t++) RP[t] = RP[R_PARENT[t]] * T[3 + R_COORD[t]][R_POWER[t]];
    hexaflex_cik_sums(TP, RP, COEFFICIENTS[cell], W);
    /* dL = G^-T W by Gaussian elimination with partial pivoting on [G^T | W]. */
    for (i = 0; i < 6; i++) G[i][6] = W[i];
    for (k = 0; k < 6; k++) {
        int p = k;
        for (i = k + 1; i < 6; i++) if (fabs(G[i][k]) > fabs(G[p][k])) p = i;
        if (p != k) for (j = k; j < 7; j++) { double h = G[k][j]; G[k][j] = G[p][j]; G[p][j] = h; }
        G[k][k] = 1.0 / G[k][k];                    /* kept inverted for the back substitution */
        for (i = k + 1; i < 6; i++) {
            double f = G[i][k] * G[k][k];
            for (j = k + 1; j < 7; j++) G[i][j] -= f * G[k][j];
        }
    }
    for (k = 5; k >= 0; k--) {
        double v = G[k][6];
        for (j = k + 1; j < 6; j++) v -= G[k][j] * W[j];
        W[k] = v * G[k][k];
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
    groups = [-(-n // 4) for n in runs]                  # each run padded to whole groups of 4
    padded = 4 * sum(groups)
    blocks, at = [], 0
    for n, g in zip(runs, groups, strict=True):
        block = np.zeros(coefficients.shape[:2] + (4 * g,))
        block[..., :n] = coefficients[..., at:at + n]
        blocks.append(block)
        at += n
    coefficients = np.concatenate(blocks, axis=2) if blocks else coefficients
    coefficients = coefficients.reshape(len(coefficients), 6, padded // 4, 4).transpose(0, 2, 1, 3)
    head = (f"/* Corrected inverse kinematics of a hexaflex 6-PSS platform, generated by\n"
            f"   mechanism.bench.realtime ({cells[0]} x {cells[1]} x {cells[2]} cells, "
            f"{len(exponents)}" f" terms each, degree <= {degree}). C99, libm only; reentrant.\n"
            "   int hexaflex_cik(const double pose[6], double inputs[6]): pose [x, y, z mm from\n"
            "   home, rx, ry, rz rad] -> slider inputs mm; returns 0 inside the fitted region,\n"
            "   else\n"
            "   " + "; ".join(f"{k} {v}" for k, v in status.items() if k) + "\n"
            "   (inputs then NaN). */\n"
            "#include <math.h>\n\n" + _VECTORS +
            f"#define TERMS {len(exponents)}\n"
            f"#define PADDED {padded}  /* each rotation part's run padded to whole groups of 4 */\n"
            f"#define TRANSLATION_GROUPS {-(-len(translation) // 4)}\n"
            f"#define DEGREE {degree}\n"
            f"#define TRANSLATION_PARTS {len(translation)}\n"
            f"#define ROTATION_PARTS {len(rotation)}\n"
            f"static const double HOME_HEIGHT = {arrays['home_height']!r};   /* mm */\n"
            f"#define SERIES {int(np.max(arrays['max_rotation']) <= 0.25)}"
            "  /* sin, cos by series (|angles| <= 0.25 rad), else libm */\n"
            f"static const double INVERSE_MOMENT_SCALE = {1.0 / arrays['moment_scale']!r};"
            "  /* 1/mm */\n"
            f"static const double STROKE_MIN = {arrays['stroke_min']!r}, "
            f"STROKE_MAX = {arrays['stroke_max']!r};  /* mm */\n")
    tables = [("BASE[6][3]", arrays["base"], "mm"), ("DIRECTIONS[6][3]", arrays["directions"], ""),
              ("PLATFORM[6][3]", arrays["platform"], "mm"), ("LENGTHS[6]", arrays["lengths"], "mm"),
              ("MAX_ROTATION[3]", arrays["max_rotation"], "rad"),
              ("LOWER[6]", arrays["lower"], "mm, rad"), ("UPPER[6]", arrays["upper"], "mm, rad"),
              ("INVERSE_LENGTHS[6]", 1.0 / arrays["lengths"], "1/mm"),
              ("MID[6]", arrays["lower"] + arrays["upper"], "mm, rad"),
              ("INVERSE_SPAN[6]", 1.0 / (arrays["upper"] - arrays["lower"]), "1/mm, 1/rad")]
    text = head + "".join(f"static const double {name} = {_c_array(v)};  /* {unit} */\n"
                          for name, v, unit in tables)
    text += (f"static const double COEFFICIENTS[{len(coefficients)}][PADDED / 4][6][4] "
             "HEXAFLEX_CIK_ALIGN = {\n" + ",\n".join(_c_array(c) for c in coefficients)
             + "};  /* mm; [cell][term / 4][W_k][term % 4] */\n")
    text += f"static const int CELLS[3] = {_c_array(cells)};\n"
    text += f"static const int COVERED[{len(coefficients)}] = {_c_array(arrays['covered'])};\n"
    text += f"static const int GROUPS[ROTATION_PARTS] = {_c_array(groups)};\n"
    for prefix, parts, size in (("T", translation, "TRANSLATION_PARTS"),
                                ("R", rotation, "ROTATION_PARTS")):
        for kind, values in zip(("PARENT", "COORD", "POWER"), _parents(parts), strict=True):
            text += f"static const int {prefix}_{kind}[{size}] = {_c_array(values)};\n"
    return text + _C_BODY
