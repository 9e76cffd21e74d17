"""The commissioning's choice, its table, its JSON and the configuration file it writes."""

from __future__ import annotations

from dataclasses import dataclass

import yaml

from rasidctl.commission.candidates import commissioned_document
from rasidctl.commission.verify import Verification


@dataclass
class Commissioning:
    """What ``rasidctl commission`` measured, verified and chose.

    Attributes
    ----------
    plant, drive : dict
        The identified ``plant:`` and ``drive:`` sections.
    laws : list of Verification
        Each law's verification, in the order verified.
    force_limit : float
        The amplifier's limit [N] a verified law must stay within.
    measured_on : str
        How the runs were scored (``emulator ground truth`` or ``estimate``).
    out : str, optional
        The file written.
    """

    plant: dict
    drive: dict
    laws: list[Verification]
    force_limit: float
    measured_on: str
    out: str | None = None

    @property
    def chosen(self) -> str | None:
        """The accepted law of the smallest tip MSE (``None``: none accepted)."""
        accepted = [v for v in self.laws if v.accepted(self.force_limit)]
        return min(accepted, key=lambda v: v.tip_mse_mm2).controller if accepted else None

    def as_dict(self) -> dict:
        """The ``--json`` object: ``{"plant", "drive", "laws": [...], "chosen", "out"}``."""
        return {"plant": dict(self.plant), "drive": dict(self.drive),
                "laws": [{"controller": v.controller, "exit_code": v.exit_code, "tip_mse_mm2": v.tip_mse_mm2,
                          "max_tip_error_mm": v.max_tip_error_mm, "peak_force_N": v.peak_force_N,
                          "force_limit_ticks": v.force_limit_ticks, "stage": v.stage, "exit_reason": v.exit_reason,
                          "accepted": v.accepted(self.force_limit), "scored_on": v.scored_on} for v in self.laws],
                "chosen": self.chosen, "measured_on": self.measured_on, "out": self.out}

    def text(self) -> str:
        """The table of every law's verification and the choice."""
        chosen = self.chosen
        lines = [f"  {'law':<11} {'verdict':<9} {'tip MSE [mm²]':>14} {'max [mm]':>9} {'peak [N]':>9} "
                 f"{'at limit':>8}  how it ended"]
        for v in self.laws:
            verdict = "chosen" if v.controller == chosen else "accepted" if v.accepted(self.force_limit) else "refused"
            mse = f"{v.tip_mse_mm2:.3g}" if v.tip_mse_mm2 is not None else "-"
            top = f"{v.max_tip_error_mm:.3g}" if v.max_tip_error_mm is not None else "-"
            peak = f"{v.peak_force_N:.1f}" if v.peak_force_N is not None else "-"
            lines.append(f"  {v.controller:<11} {verdict:<9} {mse:>14} {top:>9} {peak:>9} {v.force_limit_ticks:>8}  "
                         f"{v.stage} move: {self.why(v)}")
        lines.append(f"  scored on the {self.measured_on}; a law is accepted when both moves complete with no tick "
                     f"at the {self.force_limit:g} N limit")
        lines.append(f"  chosen: {chosen}" if chosen else "  chosen: none (no law was accepted; nothing written)")
        return "\n".join(lines)

    def why(self, v: Verification) -> str:
        """How ``v``'s last run ended, and why it was not accepted if it completed."""
        ended = f"{v.exit_reason} (exit {v.exit_code})"
        if v.exit_code == 0 and not v.accepted(self.force_limit) and v.exit_reason == "trajectory complete":
            return f"{ended}, but {v.force_limit_ticks} ticks at the {self.force_limit:g} N limit"
        return ended

    def config_text(self, base: dict, header: list) -> str:
        """The configuration file: ``header`` as comments, then ``base`` with the identified
        sections, ``control.law`` the chosen law and its tuned values."""
        law = self.chosen
        document = commissioned_document(base, self.plant, self.drive, law)
        chosen = next(v for v in self.laws if v.controller == law)
        comments = [*header, f"chosen: {law}, tip MSE {chosen.tip_mse_mm2:.4g} mm^2, max {chosen.max_tip_error_mm:.4g} mm, "
                    f"peak {chosen.peak_force_N:.1f} N on the {chosen.stage} move (scored on the {self.measured_on})"]
        for v in self.laws:
            if v.controller != law:
                mse = f"{v.tip_mse_mm2:.4g} mm^2" if v.tip_mse_mm2 is not None else "no score"
                comments.append(f"  {v.controller}: {v.stage} move: {self.why(v)}, {mse}")
        body = yaml.safe_dump(document, sort_keys=False, default_flow_style=False, allow_unicode=True)
        return "".join(f"# {line}\n" for line in comments) + body
