"""The ``linuxcnc`` export format: LinuxCNC ``genhexkins`` HAL settings of a calibrated Gough platform.

LinuxCNC's generalised hexapod kinematics (``genhexkins``) describe strut ``N`` (0..5) by its
base joint ``genhexkins.base.N.{x,y,z}`` in the base (world) frame and its platform joint
``genhexkins.platform.N.{x,y,z}`` in the platform frame; its joint ``N`` position is the strut
length, joint to joint. pmcal's leg ``N + 1`` is strut ``N``: ``A`` is the base joint, ``B``
the platform joint, and the strut length is ``rho0 + q`` (``rho0 + g q`` with an encoder
gain), ``q`` the encoder reading. ``rho0`` is not a kinematics setting: it goes into the
joint's homing, so the joint reads the strut length (comment lines of the export).
LinuxCNC's pose ``X Y Z A B C`` uses the same roll-pitch-yaw convention as pmcal,
``R = Rz(C) Ry(B) Rx(A)``, with the angles in degrees.
"""

from __future__ import annotations

import pmcal

__all__ = ["LinuxCNCExporter"]

_JOINTS = ("Ax", "Ay", "Az", "Bx", "By", "Bz", "rho0")


class LinuxCNCExporter(pmcal.Exporter):
    """``setp genhexkins.base.N.x ...`` lines for a six-strut platform, legs 1-6 as struts 0-5."""

    name = "linuxcnc"
    description = "LinuxCNC genhexkins HAL settings (setp genhexkins.base.N.x ...), legs 1-6 as struts 0-5"
    suffix = ".hal"

    def check(self, model: pmcal.KinematicModel) -> None:
        """Refuse a mechanism that is not a six-strut platform with joints ``A``, ``B`` and ``rho0``.

        Parameters
        ----------
        model : KinematicModel
        """
        missing = [n for n in _JOINTS if n not in model.parameter_names]
        if model.n_legs != 6 or missing:
            raise pmcal.DataError(
                f"the linuxcnc (genhexkins) format describes six struts with parameters {list(_JOINTS)}; "
                f"{model.name} has {model.n_legs} legs" + (f" and no {missing}" if missing else "")
            )

    def render(self, model, params, std, *, units, header):
        """The HAL text: comments, then the ``setp`` lines.

        Returns
        -------
        str
        """
        names = list(model.parameter_names)

        def value(k: int, name: str) -> float:
            return pmcal.convert_length(float(params.array[k, names.index(name)]), "m", units)[0]

        out = [f"# {line}" for line in header]
        out += [
            "# LinuxCNC genhexkins settings: pmcal legs 1-6 are struts 0-5.",
            f"# Lengths in {units}. base.N = base joint A of strut N (base/world frame);",
            "# platform.N = platform joint B of strut N (platform frame).",
            "# Pose: LinuxCNC's A, B, C are pmcal's a, b, c (R = Rz(C) Ry(B) Rx(A)), in degrees instead of rad.",
        ]
        for k, leg in enumerate(model.legs):
            out.append(f"# strut {k}: pmcal leg {leg}")
            for axis in "xyz":
                out.append(f"setp genhexkins.base.{k}.{axis} {value(k, 'A' + axis)!r}")
            for axis in "xyz":
                out.append(f"setp genhexkins.platform.{k}.{axis} {value(k, 'B' + axis)!r}")
        out += [
            "#",
            "# Strut length offset (joint homing). genhexkins's joint N position is the strut length, joint A to",
            "# joint B; pmcal's encoder reading q is length - rho0. Set the joint to read rho0 at q = 0: with the",
            "# home switch at encoder reading q_home, [JOINT_N]HOME_OFFSET = rho0 + q_home (and HOME, the position",
            "# after homing, in the same units). rho0 per strut:",
        ]
        for k, leg in enumerate(model.legs):
            line = f"#   strut {k} (leg {leg}): rho0 = {value(k, 'rho0')!r} {units}"
            if "g" in names:
                g = float(params.array[k, names.index("g")])
                line += f"; encoder gain g = {g!r}: divide [JOINT_{k}]INPUT_SCALE by g (length = rho0 + g q)"
            out.append(line)
        return "\n".join(out) + "\n"
