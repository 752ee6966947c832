"""The whole-test bundle: one sealed plain-JSON file that says everything a test runs with.

A whole-test bundle (``kind`` ``"test"``) holds the realization and the rig
configuration it runs on, the discrete numerical substructure with its
prediction rows and the reference structure (for the pre-run checks), the
compensators (a filter bundle's table, by role), the parameters, delays and
cart drive of the test, limits and the detector's settings, and provenance.
The schema is documented in ``docs/rths-loops.md``; the seal and the parsing
are those of every bundle (:mod:`rths_runtime.bundle.seal`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from rths_runtime import rig as _rig
from rths_runtime.dsp.detector import DETECTOR_DEFAULTS
from rths_runtime.dsp.sos import SosFilter
from rths_runtime.dsp.statespace import DiscreteModel
from rths_runtime.errors import BundleError, TestError

from .filter_bundle import filter_bundle
from .seal import (FS_RTOL, SCHEMA_VERSION, check_schema, check_seal, fail, parse_bundle_json, plain_json,
                   read_bundle_text, seal)

__all__ = ["TEST_KIND", "REALIZATIONS", "ROLES", "CONFIG_OF", "DETECTOR_DEFAULTS", "TestError", "TestBundle",
           "test_bundle_document", "load_test_bundle", "loads_test_bundle", "write_test_bundle"]

#: ``kind`` of a whole-test bundle (the filter part follows :mod:`rths_runtime.bundle.filter_bundle`).
TEST_KIND = "test"
#: Realizations a test bundle may describe: 0 is open-loop playback.
REALIZATIONS = (0, 1, 2)
#: Compensator roles per realization: what each filter reads.
ROLES = {
    0: ("table",),
    1: ("table", "floor2_acc"),
    2: ("floor1_acc", "mass", "table"),
}
#: Rig configuration each realization runs on.
CONFIG_OF = {0: None, 1: "top", 2: "bottom"}
#: Signals the compensator roles read and write, with their SI unit.
_ROLE_UNIT = {"table": "m", "floor2_acc": "m/s^2", "floor1_acc": "m/s^2", "mass": "m/s^2"}
#: Keys of the ``parameters`` object each realization needs (kg).
_PARAMETERS = {0: (), 1: ("m1", "m2"), 2: ("m2", "m_amd", "dm", "p")}
#: Keys of the ``cart`` object (Realization 2): N/V, N s/m, N, m/s, Hz, V/m, V s/m.
_CART_KEYS = ("force_per_volt", "damping", "coulomb", "v_smooth", "washout_hz", "cart_kp", "cart_kd")
#: Rows of the cart's drift filter (relative position, velocity, acceleration).
_DRIFT_ROWS = ("x", "v", "a")
#: Outputs the numerical model must provide (prediction rows), per realization.
_OUTPUTS = {1: ("x_cmd", "xdd_cmd", "floor1_acc", "x", "v"), 2: ("Vs_cmd", "floor2_acc", "Vs", "u", "w")}
_MAX_STATES = 40


def _num(source, value, where, positive=False, nonneg=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        fail(source, f"{where} must be a finite number, got {value!r}")
    if positive and not value > 0:
        fail(source, f"{where} must be > 0, got {value!r}")
    if nonneg and value < 0:
        fail(source, f"{where} must be >= 0, got {value!r}")
    return float(value)


def _matrix(source, rows, n_rows, n_cols, where):
    if not isinstance(rows, list) or len(rows) != n_rows:
        fail(source, f"{where} must be a list of {n_rows} rows")
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != n_cols:
            fail(source, f"{where}[{i}] must be a list of {n_cols} numbers")
        out.append([_num(source, v, f"{where}[{i}][{j}]") for j, v in enumerate(row)])
    return out


def _is_stable(a):
    """True when every eigenvalue of ``a`` lies inside the unit circle.

    Repeated squaring: ``||A^(2^j)||_inf < 1`` for some ``j`` proves a
    spectral radius below 1; growth beyond 1e100 (or 60 squarings without
    shrinking, a radius within ~1e-18 of 1) is taken as not stable.
    """
    n = len(a)
    p = [row[:] for row in a]
    for _ in range(60):
        norm = max(sum(abs(v) for v in row) for row in p)
        if norm < 1.0:
            return True
        if not norm < 1e100:
            return False
        p = [[sum(p[i][m] * p[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
    return False


def _check_numerical(source, num, realization, fs):
    where = "numerical"
    if not isinstance(num, dict):
        fail(source, f"{where} must be an object")
    for key in ("A", "B", "inputs", "states", "outputs", "discretization", "stories", "split"):
        if key not in num:
            fail(source, f"{where} lacks the field {key!r}")
    states, inputs = num["states"], num["inputs"]
    if not (isinstance(states, list) and 0 < len(states) <= _MAX_STATES and all(isinstance(s, str) for s in states)):
        fail(source, f"{where}.states must be a list of 1..{_MAX_STATES} names")
    n = len(states)
    want_inputs = ["xg_acc", "Vs"] if realization == 1 else ["floor1_acc"]
    if inputs != want_inputs:
        fail(source, f"{where}.inputs must be {want_inputs} for Realization {realization}, got {inputs!r}")
    m = len(inputs)
    a = _matrix(source, num["A"], n, n, f"{where}.A")
    _matrix(source, num["B"], n, m, f"{where}.B")
    disc = num["discretization"]
    if not isinstance(disc, dict) or disc.get("method") not in ("zoh", "foh", "tustin"):
        fail(source, f"{where}.discretization.method must be 'zoh', 'foh' or 'tustin'")
    dfs = _num(source, disc.get("fs", "missing"), f"{where}.discretization.fs", positive=True)
    if abs(dfs - fs) > FS_RTOL * fs:
        fail(source, f"{where} was discretized at {dfs:g} Hz, the bundle runs at {fs:g} Hz")
    outs = num["outputs"]
    if not isinstance(outs, dict):
        fail(source, f"{where}.outputs must be an object")
    for name in _OUTPUTS[realization]:
        if name not in outs:
            fail(source, f"{where}.outputs lacks {name!r} (Realization {realization} needs "
                          f"{', '.join(_OUTPUTS[realization])})")
        row = outs[name]
        if not isinstance(row, dict):
            fail(source, f"{where}.outputs[{name!r}] must be an object with 'C' and 'D'")
        _matrix(source, [row.get("C")], 1, n, f"{where}.outputs[{name!r}].C")
        _matrix(source, [row.get("D")], 1, m, f"{where}.outputs[{name!r}].D")
        _num(source, row.get("horizon", 0.0), f"{where}.outputs[{name!r}].horizon")
    if not _is_stable(a):
        fail(source, f"{where}.A is not stable (spectral radius >= 1): the numerical substructure diverges")
    ref = num.get("reference")
    if not isinstance(ref, dict):
        fail(source, f"{where}.reference (the whole reference structure, for the pre-run checks) is missing")
    nr = len(ref.get("A", []))
    _matrix(source, ref.get("A"), nr, nr, f"{where}.reference.A")
    _matrix(source, ref.get("B"), nr, 1, f"{where}.reference.B")
    if not _is_stable(ref["A"]):
        fail(source, f"{where}.reference.A is not stable")
    routs = ref.get("outputs")
    need = ("x", "v") if realization == 1 else ("u", "w", "a1", "Vs")
    if not isinstance(routs, dict) or any(k not in routs for k in need):
        fail(source, f"{where}.reference.outputs must have the rows {', '.join(need)}")
    for name in need:
        _matrix(source, [routs[name].get("C")], 1, nr, f"{where}.reference.outputs[{name!r}].C")
    st = num["stories"]
    if not isinstance(st, dict):
        fail(source, f"{where}.stories must be an object with masses, stiffness, damping")
    for key in ("masses", "stiffness", "damping"):
        vals = st.get(key)
        if not isinstance(vals, list) or not vals:
            fail(source, f"{where}.stories.{key} must be a non-empty list")
        for i, v in enumerate(vals):
            _num(source, v, f"{where}.stories.{key}[{i}]", nonneg=True)


def _check_force_loop(source, loop, fs):
    """``cart.force_loop``: a stable reference, a controller whose poles may reach ``|z| = 1`` (integrators)."""
    import cmath

    if not isinstance(loop, dict):
        fail(source, "cart.force_loop must be an object (reference, controller)")
    lag = loop.get("position_lag", 0.0)
    if isinstance(lag, bool) or not isinstance(lag, (int, float)) or not 0.0 <= lag * fs <= 2.0:
        fail(source, f"cart.force_loop.position_lag must be a delay in s from 0 to 2 samples, got {lag!r}")
    for key, limit in (("reference", 1.0), ("controller", 1.0 + 1e-9)):
        rows = loop.get(key)
        where = f"cart.force_loop.{key}"
        if not isinstance(rows, list) or not rows:
            fail(source, f"{where} must be a non-empty list of sections")
        for i, row in enumerate(rows):
            _matrix(source, [row], 1, 6, f"{where}[{i}]")
            if row[3] != 1.0:
                fail(source, f"{where}[{i}] must have a0 == 1 (scipy sosfilt convention), got {row[3]!r}")
            disc = cmath.sqrt(row[4] * row[4] - 4.0 * row[5])
            for pole in ((-row[4] + disc) / 2.0, (-row[4] - disc) / 2.0):
                if abs(pole) >= limit:
                    fail(source, f"{where}[{i}] has a pole of |z| = {abs(pole):.6g} (allowed: "
                                 f"{'< 1' if key == 'reference' else '<= 1, integrators'})")


def _check_compensators(source, comps, realization, fs):
    if not isinstance(comps, dict):
        fail(source, "'compensators' must be an object mapping roles to filters")
    roles = ROLES[realization]
    for role in comps:
        if role not in roles:
            fail(source, f"compensator role {role!r} is not used by Realization {realization} "
                          f"(roles: {', '.join(roles)})")
    if comps:
        # The filter part is exactly a filter bundle's table: validate it with that schema.
        try:
            filter_bundle(fs, comps)
        except BundleError as exc:
            message = str(exc).split(": ", 1)[-1]
            fail(source, f"compensators: {message}")
        for role, spec in comps.items():
            unit = spec["input"]["unit"]
            if unit != _ROLE_UNIT[role] or spec["output"]["unit"] != _ROLE_UNIT[role]:
                fail(source, f"compensators[{role!r}] must read and write {_ROLE_UNIT[role]}, "
                              f"got {unit} -> {spec['output']['unit']}")


def _validate_test(document, source, fs=None, sealed=True):
    check_schema(document, source)
    if document.get("kind") != TEST_KIND:
        fail(source, f"is a {document.get('kind')!r} bundle, expected a whole-test bundle (kind {TEST_KIND!r})")
    if sealed:
        check_seal(document, source)
    bfs = _num(source, document.get("fs", "missing"), "fs", positive=True)
    if fs is not None and abs(bfs - fs) > FS_RTOL * abs(fs):
        fail(source, f"sample rate {bfs:g} Hz differs from the loop's {fs:g} Hz")
    r = document.get("realization")
    if isinstance(r, bool) or r not in REALIZATIONS:
        fail(source, f"realization must be one of {REALIZATIONS} (0: open-loop playback), got {r!r}")
    config = document.get("configuration")
    if CONFIG_OF[r] is not None and config != CONFIG_OF[r]:
        fail(source, f"Realization {r} runs on configuration {CONFIG_OF[r]!r}, the bundle says {config!r}")
    if config not in _rig.CONFIGURATIONS:
        fail(source, f"configuration must be one of {', '.join(_rig.CONFIGURATIONS)}, got {config!r}")
    for key in ("parameters", "delays", "limits", "channels", "provenance", "detector", "cart", "uncertainty"):
        if key in document and not isinstance(document[key], dict):
            fail(source, f"'{key}' must be an object")
    params = document.get("parameters", {})
    for key in _PARAMETERS[r]:
        _num(source, params.get(key, "missing"), f"parameters.{key}", positive=key != "dm", nonneg=True)
    delays = document.get("delays", {})
    for key in ("sensor", "actuator"):
        if r:
            _num(source, delays.get(key, "missing"), f"delays.{key}", nonneg=True)
    if r:
        _check_numerical(source, document.get("numerical"), r, bfs)
    if r == 2:
        cart = document.get("cart", {})
        for key in _CART_KEYS:
            _num(source, cart.get(key, "missing"), f"cart.{key}", nonneg=True)
        if not cart["force_per_volt"] > 0 or not 0 < cart["washout_hz"] < bfs / 2:
            fail(source, "cart.force_per_volt must be > 0 and cart.washout_hz in (0, fs/2)")
        drift = cart.get("drift")
        if not isinstance(drift, dict):
            fail(source, "cart.drift (the drift filter: A, B, outputs x, v, a) is missing")
        nd = len(drift.get("A", []))
        _matrix(source, drift.get("A"), nd, nd, "cart.drift.A")
        _matrix(source, drift.get("B"), nd, 1, "cart.drift.B")
        if not _is_stable(drift["A"]):
            fail(source, "cart.drift.A is not stable")
        outs = drift.get("outputs")
        if not isinstance(outs, dict) or any(k not in outs for k in _DRIFT_ROWS):
            fail(source, f"cart.drift.outputs must have the rows {', '.join(_DRIFT_ROWS)}")
        for k in _DRIFT_ROWS:
            _matrix(source, [outs[k].get("C")], 1, nd, f"cart.drift.outputs[{k!r}].C")
            _matrix(source, [outs[k].get("D")], 1, 1, f"cart.drift.outputs[{k!r}].D")
        if cart.get("force_loop") is not None:
            _check_force_loop(source, cart["force_loop"], bfs)
    required = document.get("required_roles", [])
    if not isinstance(required, list):
        fail(source, "'required_roles' must be a list of compensator roles")
    comps = document.get("compensators", {})
    _check_compensators(source, comps, r, bfs)
    for role in required:
        if role not in ROLES[r]:
            fail(source, f"required role {role!r} is not a role of Realization {r} ({', '.join(ROLES[r])})")
        if role not in comps:
            fail(source, f"the compensator for role {role!r} is missing (required: {', '.join(required)})")
    det = document.get("detector", {})
    for key in det:
        if key not in DETECTOR_DEFAULTS:
            fail(source, f"detector.{key} is unknown (keys: {', '.join(DETECTOR_DEFAULTS)})")
        _num(source, det[key], f"detector.{key}", positive=True)
    lim = document.get("limits", {})
    for key, value in lim.items():
        _num(source, value, f"limits.{key}", positive=True)
    for key, value in document.get("uncertainty", {}).items():
        if key != "sources":
            _num(source, value, f"uncertainty.{key}", nonneg=True)


class TestBundle:
    """A loaded, checked whole-test bundle.

    Attributes
    ----------
    document : dict
        The parsed document (read-only by convention).
    source : str
        File name or ``"<string>"``.
    fs : float
        Loop rate, Hz.
    realization : int
        0 (open-loop playback), 1 or 2.
    configuration : str
        Rig configuration the test needs.
    parameters, delays, cart, limits, detector, provenance : dict
        The corresponding objects (SI units; see ``docs/rths-loops.md``).
    """

    __test__ = False

    def __init__(self, document, source):
        self.document = document
        self.source = source
        self.fs = float(document["fs"])
        self.realization = document["realization"]
        self.configuration = document["configuration"]
        self.parameters = dict(document.get("parameters", {}))
        self.delays = dict(document.get("delays", {}))
        self.cart = dict(document.get("cart", {}))
        self.limits = dict(document.get("limits", {}))
        self.detector = dict(DETECTOR_DEFAULTS, **document.get("detector", {}))
        self.provenance = dict(document.get("provenance", {}))
        self.compensators = dict(document.get("compensators", {}))

    def make_filter(self, role):
        """A fresh filter for a compensator role.

        Parameters
        ----------
        role : str
            One of ``ROLES[realization]``.

        Returns
        -------
        rths_runtime.dsp.SosFilter or None
            None when the bundle has no compensator for ``role``.
        """
        spec = self.compensators.get(role)
        return None if spec is None else SosFilter(spec["sos"])

    def model(self):
        """The numerical substructure as a :class:`DiscreteModel` (zero state)."""
        return DiscreteModel(self.document["numerical"])

    def rig_gains(self):
        """Servo-gain overrides the test needs (dict for :class:`~rths_runtime.rig.Rig` ``gains``)."""
        if self.realization != 2:
            return {}
        return {"cart_kp": self.cart["cart_kp"], "cart_kd": self.cart["cart_kd"]}

    def rig_limits(self):
        """Trip-limit overrides the test needs (dict for :class:`~rths_runtime.rig.Rig` ``limits``).

        Realization 2 drives cart 1: the bundle's ``limits.cart_stroke`` (m),
        when it has one, is the rig's cart-stroke interlock for the test (the
        cart's reference and its measured position).
        """
        if self.realization != 2 or "cart_stroke" not in self.limits:
            return {}
        return {"cart_stroke": float(self.limits["cart_stroke"])}

    def __repr__(self):
        return (f"TestBundle({self.source!r}, realization={self.realization}, fs={self.fs} Hz, "
                f"compensators={sorted(self.compensators)})")


def test_bundle_document(fs, realization, configuration, *, numerical=None, parameters=None, delays=None,
                         compensators=None, cart=None, limits=None, detector=None, channels=None,
                         required_roles=None, provenance=None, uncertainty=None):
    """Build, seal and validate a whole-test bundle document.

    Parameters
    ----------
    fs : float
        Loop rate, Hz.
    realization : int
        0 (playback), 1 or 2.
    configuration : str
        Rig configuration (``CONFIG_OF[realization]`` for 1 and 2).
    numerical : dict, optional
        Discrete numerical substructure (see ``docs/rths-loops.md``).
    parameters, delays, compensators, cart, limits, detector, channels : dict, optional
        The bundle's objects (plain JSON, SI units).
    required_roles : list of str, optional
        Compensator roles the test refuses to run without.
    provenance : dict, optional
        Where everything came from.
    uncertainty : dict, optional
        What the identification reports of its own spread, for the pre-run
        check (:func:`rths_runtime.loops.preflight.preflight`): numbers >= 0
        (``accel_noise`` m/s^2 rms per sample, relative spreads) and their
        ``sources``.

    Returns
    -------
    dict
        The sealed, validated document.
    """
    document = {"schema": SCHEMA_VERSION, "kind": TEST_KIND, "fs": float(fs),
                "realization": realization, "configuration": configuration,
                "parameters": parameters or {}, "delays": delays or {}, "compensators": compensators or {},
                "limits": limits or {}, "channels": channels or {}, "provenance": provenance or {},
                "required_roles": list(required_roles or [])}
    for key, value in (("numerical", numerical), ("cart", cart), ("detector", detector),
                       ("uncertainty", uncertainty)):
        if value is not None:
            document[key] = value
    document = seal(plain_json(document, "<new test bundle>"))
    _validate_test(document, "<new test bundle>")
    return document


def write_test_bundle(path, document):
    """Validate a whole-test bundle document and write it as UTF-8 JSON.

    Parameters
    ----------
    path : str or pathlib.Path
        File to write.
    document : dict
        A sealed document (:func:`test_bundle_document`).

    Returns
    -------
    pathlib.Path
    """
    _validate_test(document, str(path))
    from rths_runtime.atomic import atomic_path

    text = json.dumps(document, indent=1, sort_keys=True, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:  # a reader never sees half a bundle
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(path)


def loads_test_bundle(text, fs=None, source="<string>"):
    """Parse and check a whole-test bundle from JSON text.

    Parameters
    ----------
    text : str
        The JSON document.
    fs : float, optional
        The loop's rate, Hz (see :func:`load_test_bundle`).
    source : str
        Name used in error messages.

    Returns
    -------
    TestBundle
    """
    document = parse_bundle_json(text, source)
    _validate_test(document, source, fs=fs)
    return TestBundle(document, source)


def load_test_bundle(path, fs=None):
    """Load and check a whole-test bundle file.

    Parameters
    ----------
    path : str or pathlib.Path
        The bundle.
    fs : float, optional
        The loop's rate, Hz; a bundle made for another rate is refused.

    Returns
    -------
    TestBundle

    Raises
    ------
    rths_runtime.errors.BundleError
        Unreadable, not JSON, wrong schema or kind, another loop rate, a
        realization/configuration mismatch, a missing required compensator,
        an unstable numerical model or filter, or a broken seal; the one-line
        message starts with the file name.
    """
    return loads_test_bundle(read_bundle_text(path), fs=fs, source=str(path))

