"""The guided campaign's steps: docs/workflow.md as a list of ``rths`` commands (:func:`campaign_steps`).

:mod:`rths_design.workflows.campaign` runs them; this module says what they
are: each :class:`Step` is one documented command with the files it reads
and writes (relative to the campaign's folder), the configuration the rig
must be in and the masses it needs weighed; :class:`Settings` is what a
campaign is (rig, twin unit, lengths, motions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

__all__ = ["SCHEMA", "STATE_FILE", "MOUNT", "WEIGH", "DEFAULTS", "QUICK", "motion_conversion", "FS", "Step",
           "Settings", "campaign_steps"]

#: Schema of ``campaign.json``.
SCHEMA = "rths.campaign/1"
#: The state file's name in the campaign's folder.
STATE_FILE = "campaign.json"
#: The instruction for each configuration the lab mounts.
MOUNT = {
    "full": "mount both stories on the table (the full structure), both carts locked",
    "top": "mount the top story alone on the table, its cart locked",
    "bottom": "mount the bottom story alone on the table and unlock its cart (cart 1 free, with its weights)",
}
#: What the lab weighs: option, instruction.
WEIGH = {
    "top": ("--top-mass", "weigh the top floor with its locked cart (plate, cart and weights)"),
    "floor": ("--floor-mass", "weigh floor 1 of the bottom story without its cart (plate and anything fixed on it)"),
    "cart": ("--cart-mass", "weigh the bottom story's cart with its weights (m_AMD)"),
}
#: Lengths of the full campaign (s) and its ground motions.
DEFAULTS = {"blwn_s": 600.0, "trial_s": 30.0, "drive_s": 30.0, "motion_s": 20.0,
            "motions": ["kanai-tajimi:0"]}
#: Quick settings (tests, rehearsals): shorter records, one short motion.
QUICK = {"blwn_s": 120.0, "trial_s": 20.0, "drive_s": 20.0, "motion_s": 10.0, "motions": ["kanai-tajimi:0"]}
#: Loop rate, Hz.
FS = 1000.0


def motion_conversion(realization, bundle):
    """How a motion becomes realization ``realization``'s table command (``rths motion`` options).

    Its band and quiet pad (:data:`rths_design.workflows.common.MOTION_BAND`,
    as the test matrix's :func:`~rths_design.workflows.matrix.matrix_motion`)
    and its scale fitted to the test bundle ``bundle``'s pre-run check
    (``--fit-bundle``: what ``rths run --bundle`` will accept).

    Parameters
    ----------
    realization : int
        1 or 2.
    bundle : str
        Path of the test bundle.

    Returns
    -------
    list of str
    """
    from rths_design.workflows.common import MOTION_BAND, MOTION_PAD

    lo, hi = MOTION_BAND[realization]
    return ["--band", f"{lo:g}", f"{hi:g}", "--pad", f"{MOTION_PAD:g}", "--fit-bundle", bundle]


@dataclass(frozen=True)
class Step:
    """One step of the campaign.

    Attributes
    ----------
    key : str
        Its name in the state file.
    argv : callable or None
        ``argv(campaign) -> list of str``: the ``rths`` command (without
        ``rths``); None for a weighing.
    inputs, outputs : tuple of str
        Files it reads and writes, relative to the campaign's folder.
    config : str or None
        The configuration the rig must be in (None: nothing moves).
    weigh : tuple of str
        Masses it weighs (keys of :data:`WEIGH`).
    kind : str
        ``"command"``, ``"weigh"`` or ``"test"`` (``rths run --bundle``: a
        refusal by its pre-run check is recorded, not a failure).
    """

    key: str
    argv: Callable | None
    inputs: tuple = ()
    outputs: tuple = ()
    config: str | None = None
    weigh: tuple = ()
    kind: str = "command"


@dataclass
class Settings:
    """What a campaign is: given once, recorded, checked on every resume.

    Attributes
    ----------
    rig : str
        ``twin`` or ``quanser[:ID]``.
    variation : float
        The twin unit's variation (0 on the rig).
    seed : int
        Seed of the twin and the excitations.
    quick : bool
        :data:`QUICK` instead of :data:`DEFAULTS`.
    motions : list of str
        Ground motions: files (AT2, two-column) or ``kanai-tajimi[:SEED]``.
    masses : dict
        Weighed masses given (``top``, ``floor``, ``cart``, kg).
    """

    rig: str
    variation: float = 0.0
    seed: int = 0
    quick: bool = False
    motions: list = field(default_factory=list)
    masses: dict = field(default_factory=dict)

    @property
    def twin(self):
        """Whether the rig is the twin."""
        return self.rig == "twin"

    def lengths(self):
        """The record lengths (s) of these settings."""
        return QUICK if self.quick else DEFAULTS

    def spec(self, config):
        """The ``--rig`` spec of configuration ``config``."""
        if self.twin:
            return f"twin:{config}" + (f":variation={self.variation:g}" if self.variation else "")
        card = self.rig.partition(":")[2]
        return f"quanser:{config}" + (f":{card}" if card else "")

    def as_dict(self):
        """The settings as the state file records them."""
        return {"rig": self.rig, "variation": self.variation, "seed": self.seed, "quick": self.quick,
                "motions": list(self.motions)}


def _motion_source(text):
    """``(PATH, extra argv)`` of a ``--motion`` value (``kanai-tajimi[:SEED]`` or a file)."""
    name, _, seed = text.partition(":")
    if name == "kanai-tajimi":
        return name, ["--seed", str(int(seed or 0))]
    return text, []


def campaign_steps(settings):
    """The steps of docs/workflow.md for ``settings``, in the order a lab runs them.

    Configurations in order: ``full`` (BLWN, modes, building), ``top`` (BLWN,
    table path and compensator, Realization 1's bundle trimmed on a trial,
    the motions scaled to its pre-run check, Realization 1), ``bottom``
    (weighing, cart drive, Realization 2 with the motions filtered and scaled
    for its own check), ``full`` again (the reference of each test's motion)
    and the evaluations.

    Parameters
    ----------
    settings : Settings
        The campaign.

    Returns
    -------
    list of Step
    """
    n = settings.lengths()
    seed = str(settings.seed)

    steps = [
        Step("excite_blwn", lambda c: ["excite", "blwn", "--duration", f"{n['blwn_s']:g}", "--seed", seed,
                                       "-o", c.path("blwn.npz")], outputs=("blwn.npz",)),
        Step("run_full", lambda c: ["run", "--rig", settings.spec("full"), "--seed", seed, "--excitation",
                                    c.path("blwn.npz"), "-o", c.path("blwn_full.rec")],
             ("blwn.npz",), ("blwn_full.rec",), config="full"),
        Step("frf_full", lambda c: ["frf", c.path("blwn_full.rec"), "--input", "table_acc", "--output", "floor1_acc",
                                    "floor2_acc", "--method", "lpm", "--band", "0.3", "20", "-o",
                                    c.path("frf_full.json"), "--plot", c.path("frf_full.png")],
             ("blwn_full.rec",), ("frf_full.json", "frf_full.png")),
        Step("modal_full", lambda c: ["modal", c.path("frf_full.json"), "--modes", "2", "--band", "0.5", "6"],
             ("frf_full.json",)),
        Step("weigh_top", None, weigh=("top",), kind="weigh"),
        Step("building", lambda c: ["building", c.path("frf_full.json"), "--stories", "2", "--known-mass", "2",
                                    f"{c.mass('top'):.6g}", "--band", "0.5", "6", "--sensor-gains",
                                    "--calibrate-from", c.path("blwn_full.rec"), "-o", c.path("building.json")],
             ("frf_full.json", "blwn_full.rec"), ("building.json",)),
        Step("run_top", lambda c: ["run", "--rig", settings.spec("top"), "--seed", seed, "--excitation",
                                   c.path("blwn.npz"), "-o", c.path("blwn_top.rec")],
             ("blwn.npz",), ("blwn_top.rec",), config="top"),
        Step("frf_table", lambda c: ["frf", c.path("blwn_top.rec"), "--input", "table_cmd", "--output", "table_pos",
                                     "--nperseg", "8000", "--band", "0.5", "10", "-o", c.path("frf_table.json")],
             ("blwn_top.rec",), ("frf_table.json",)),
        Step("fit_table", lambda c: ["fit", c.path("frf_table.json"), "--zeros", "1", "--poles", "2", "--delay",
                                     "auto", "--band", "0.5", "10", "-o", c.path("fit_table.json"), "--plot",
                                     c.path("fit_table.png")],
             ("frf_table.json",), ("fit_table.json", "fit_table.png")),
        Step("compensate_table", lambda c: ["compensate", c.path("fit_table.json"), "--fs", f"{FS:g}", "--band", "0",
                                            "10", "--method", "convex", "--max-hf-gain", "12", "-o",
                                            c.path("table_comp.json")],
             ("fit_table.json",), ("table_comp.json",)),
        Step("bundle_r1_trial", lambda c: ["bundle", "--realization", "1", "--building", c.path("building.json"),
                                           "--split", "1", "--delays-from", c.path("blwn_top.rec"), "-o",
                                           c.path("r1_trial.json")],
             ("building.json", "blwn_top.rec"), ("r1_trial.json",)),
        Step("excite_trial", lambda c: ["excite", "blwn", "--duration", f"{n['trial_s']:g}", "--rms", "0.2",
                                        "--seed", str(settings.seed + 4), "-o", c.path("trial.npz")],
             outputs=("trial.npz",)),
        Step("run_r1_trial", lambda c: ["run", "--rig", settings.spec("top"), "--seed", seed, "--bundle",
                                        c.path("r1_trial.json"), "--motion", c.path("trial.npz"), "-o",
                                        c.path("r1_trial.rec")],
             ("r1_trial.json", "trial.npz"), ("r1_trial.rec",), config="top", kind="test"),
        Step("bundle_r1", lambda c: ["bundle", "--realization", "1", "--building", c.path("building.json"),
                                     "--split", "1", "--delays-from", c.path("blwn_top.rec"), "--trim-from",
                                     c.path("r1_trial.rec"), "-o", c.path("r1.json")],
             ("building.json", "blwn_top.rec", "r1_trial.rec"), ("r1.json",)),
    ]
    quakes = [f"quake{k}" for k in range(len(settings.motions))]

    def tagged(r, q):
        # Realization 1's files keep the plain names; Realization 2's motion and reference carry its tag
        return q if r == 1 else f"r2_{q}"

    def motion_steps(r):
        out, bundle = [], f"r{r}.json"
        for q, motion in zip(quakes, settings.motions):
            source, extra = _motion_source(motion)
            duration = ["--duration", f"{n['motion_s']:g}"] if source == "kanai-tajimi" else []
            name = f"{tagged(r, q)}.npz"
            out.append(Step(f"motion_{tagged(r, q)}",
                            lambda c, s=source, e=extra + duration, name=name:
                            ["motion", s, *e, *motion_conversion(r, c.path(bundle)), "-o", c.path(name)],
                            (bundle,) + (() if source == "kanai-tajimi" else (str(Path(source).resolve()),)),
                            (name,)))
        return out

    def run_steps(r, config):
        bundle = f"r{r}.json"
        return [Step(f"run_r{r}_{q}", lambda c, q=q: ["run", "--rig", settings.spec(config), "--seed", seed,
                                                      "--bundle", c.path(bundle), "--motion",
                                                      c.path(f"{tagged(r, q)}.npz"), "-o", c.path(f"r{r}_{q}.rec")],
                     (bundle, f"{tagged(r, q)}.npz"), (f"r{r}_{q}.rec",), config=config, kind="test")
                for q in quakes]

    steps += motion_steps(1) + run_steps(1, "top")
    steps += [
        Step("weigh_bottom", None, weigh=("floor", "cart"), kind="weigh"),
        Step("excite_drive", lambda c: ["excite", "cart-drive", "--duration", f"{n['drive_s']:g}", "--seed", seed,
                                        "-o", c.path("drive.npz")], outputs=("drive.npz",)),
        Step("run_drive", lambda c: ["run", "--rig", settings.spec("bottom"), "--seed", seed, "--excitation",
                                     c.path("drive.npz"), "-o", c.path("drive.rec")],
             ("drive.npz",), ("drive.rec",), config="bottom"),
        Step("cart", lambda c: ["cart", c.path("drive.rec"), "--mass", f"{c.mass('cart'):.6g}", "--gains",
                                c.path("building.json"), "-o", c.path("cart.json")],
             ("drive.rec", "building.json"), ("cart.json",)),
        Step("bundle_r2", lambda c: ["bundle", "--realization", "2", "--building", c.path("building.json"),
                                     "--split", "1", "--delays-from", c.path("blwn_top.rec"), "--compensator",
                                     "mass=auto", "--floor-mass", f"{c.mass('floor'):.6g}", "--cart-mass",
                                     f"{c.mass('cart'):.6g}", "--cart", c.path("cart.json"), "--force-loop",
                                     "--noise-from",
                                     c.path("drive.rec"), "-o", c.path("r2.json")],
             ("building.json", "blwn_top.rec", "cart.json", "drive.rec"), ("r2.json",)),
    ]
    steps += motion_steps(2) + run_steps(2, "bottom")
    # the reference of each test: the full structure playing the same table command
    for r in (1, 2):
        for q in quakes:
            motion, ref = f"{tagged(r, q)}.npz", f"reference_{tagged(r, q)}.rec"
            steps.append(Step(f"reference_{tagged(r, q)}", lambda c, motion=motion, ref=ref:
                              ["run", "--rig", settings.spec("full"), "--seed", seed, "--excitation",
                               c.path(motion), "-o", c.path(ref)], (motion,), (ref,), config="full"))
    for q in quakes:
        for r in (1, 2):
            rec, ref = f"r{r}_{q}.rec", f"reference_{tagged(r, q)}.rec"
            steps.append(Step(f"evaluate_r{r}_{q}", lambda c, rec=rec, ref=ref:
                              ["evaluate", c.path(rec), "--reference", c.path(ref), "--gains", c.path("building.json")],
                              (rec, ref, "building.json")))
    return steps
