"""What the rig records: the per-sample row's layout and filling, the record writer, the run's metadata.

A mixin of :class:`~rths_runtime.rig.rig.Rig` (and of the servo-hydraulic rig, which overrides the layout):
the rig's state (``sample``, ``floors``, ``carts``, the card's channel lists) is the rig's; this module only
says how a row of it is written.
"""

import time
from dataclasses import asdict

from rths_runtime.errors import RigError

from .constants import DO_AMP_ENABLE, WATCHDOG_TIMEOUT

__all__ = ["Recording"]


class Recording:
    """Recording for a rig (mixin): ``record_layout``, ``attach_recorder``, ``run_metadata``."""

    def attach_recorder(self, recorder):
        """Set where the run is recorded; only before :meth:`start`.

        Parameters
        ----------
        recorder : str, os.PathLike or RecordWriter
            As the ``recorder`` argument of :class:`Rig`.
        """
        if self._started:
            raise RigError("recorder: attach it before the rig is started")
        self._recorder_spec = recorder

    # --- recording layout ------------------------------------------------------
    def record_layout(self):
        """Channel names and units of the rig's per-sample record row.

        Returns
        -------
        names, units : list of str
            Calibrated SI channels (names of docs/record-format.md), the servo's internal
            signals, then the raw card channels (``ai0``, ``enc0``, ``di3``,
            ``ao0``, ``do1``...).
        """
        names = ["t", "table_cmd", "table_pos", "table_vel", "table_acc", "table_current", "loop_time"]
        units = ["s", "m", "m", "m/s", "m/s^2", "A", "s"]
        for f in self.floors:
            names.append(f"floor{f}_acc")
            units.append("m/s^2")
        for c in self.carts:
            names.append(f"cart{c}_acc")
            units.append("m/s^2")
        for c in sorted(self._enc_cart):
            names += [f"cart{c}_cmd", f"cart{c}_pos", f"cart{c}_ff"]
            units += ["m", "m", "V"]
        names += [f"ai{c}" for c in self.ai_channels] + [f"enc{c}" for c in self.enc_channels]
        units += ["V"] * len(self.ai_channels) + ["count"] * len(self.enc_channels)
        names += [f"di{c}" for c in self.di_channels] + [f"ao{c}" for c in self.ao_channels]
        units += ["1"] * len(self.di_channels) + ["V"] * len(self.ao_channels)
        names.append(f"do{DO_AMP_ENABLE}")
        units.append("1")
        return names, units

    def _fill_row(self, loop_time):
        s = self.sample
        r = self._row
        r[0] = s.t
        r[1] = self._table_cmd
        r[2] = s.table_pos
        r[3] = s.table_vel
        r[4] = s.table_acc
        r[5] = self._current
        r[6] = loop_time
        i = 7
        for f in self.floors:
            r[i] = s.floor1_acc if f == 1 else s.floor2_acc
            i += 1
        for c in self.carts:
            r[i] = s.cart1_acc if c == 1 else s.cart2_acc
            i += 1
        for c in sorted(self._enc_cart):
            r[i] = self._cart_ref[c]
            r[i + 1] = s.cart1_pos if c == 1 else s.cart2_pos
            r[i + 2] = self._cart_ff[c]
            i += 3
        for seq in (s.ai, s.enc, s.di, self._ao):
            for v in seq:
                r[i] = v
                i += 1
        r[i] = 1.0 if self._amp_on else 0.0
        return r

    def _record(self, loop_time):
        if self.recorder is not None:
            self.recorder.append(self._fill_row(loop_time))
            self._recorded = self.sample.k

    def _open_recorder(self):
        spec = self._recorder_spec
        if spec is None:
            return
        from rths_runtime.log import RecordWriter  # the rig works without recording

        if isinstance(spec, RecordWriter):
            if spec.channels != self.names:
                raise RigError(f"recorder {spec.path}: channels differ from Rig.record_layout()")
            self.recorder = spec
            return
        self.recorder = RecordWriter(spec, self.names, self.units, self.fs, self.run_metadata())

    def run_metadata(self):
        """Run description for a record header (rig, configuration, rates, versions, seed, limits, gains)."""
        import platform

        try:
            from importlib.metadata import version

            rths_version = version("rths")
        except Exception:  # not installed (running from a source tree)
            rths_version = "unknown"
        meta = {
            "rig": "Quanser Shake Table II + AMD-2",
            "card": getattr(self.card, "name", type(self.card).__name__),
            "configuration": self.config,
            "fs": self.fs,
            "watchdog_timeout": WATCHDOG_TIMEOUT,
            "seed": getattr(self.card, "seed", None),
            "limits": asdict(self.limits),
            "gains": asdict(self.gains),
            "start_time_unix": time.time(),
            "versions": {"rths": rths_version, "python": platform.python_version()},
        }
        meta.update(self._metadata)
        return meta
