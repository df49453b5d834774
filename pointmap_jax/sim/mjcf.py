"""A small MJCF writer for the procedural kitchen: bodies, geoms with a surface class (for per-episode colour
palettes) and a contact role (for explicit contact pairs), joints and sites.

Contacts are explicit (`<pair>` elements built from the roles) because MJX has no broadphase: every geom pair
that the contype/conaffinity bits allow is tested on every physics substep, so the kitchen lists only the pairs
a task can need (fingertips x fixture parts and objects, object bottoms x supports). Every geom is written with
contype = conaffinity = 0.
"""

import dataclasses

ROLES = ("visual", "interactive", "support", "object", "receptacle", "finger")


def fmt(values) -> str:
    """Space-joined numbers at 0.1 mm / 1e-4 precision (MJCF attribute text)."""
    if isinstance(values, int | float):
        return f"{values:.4f}".rstrip("0").rstrip(".") if isinstance(values, float) else str(values)
    return " ".join(fmt(float(v)) for v in values)


@dataclasses.dataclass
class Mjcf:
    """Accumulates worldbody XML. `surface[geom] = class` drives palettes; `roles[role]` lists geom names."""

    lines: list[str] = dataclasses.field(default_factory=list)
    surface: dict[str, str] = dataclasses.field(default_factory=dict)
    roles: dict[str, list[str]] = dataclasses.field(default_factory=lambda: {r: [] for r in ROLES})

    def body(self, name: str, pos, quat=None) -> "Mjcf":
        q = f' quat="{fmt(quat)}"' if quat is not None else ""
        self.lines.append(f'<body name="{name}" pos="{fmt(pos)}"{q}>')
        return self

    def end(self) -> "Mjcf":
        self.lines.append("</body>")
        return self

    def geom(
        self, name: str, kind: str, pos, size, surface: str, role: str = "visual", *, quat=None, **attrs
    ) -> "Mjcf":
        """A geom of `kind` (box, sphere, capsule, cylinder, ...) with half-sizes `size`, coloured by `surface`."""
        if role not in ROLES:
            raise ValueError(f"geom {name!r}: role must be one of {ROLES}, got {role!r}")
        extra = "".join(f' {k}="{fmt(v) if not isinstance(v, str) else v}"' for k, v in attrs.items())
        q = f' quat="{fmt(quat)}"' if quat is not None else ""
        self.lines.append(
            f'<geom name="{name}" type="{kind}" pos="{fmt(pos)}" size="{fmt(size)}"{q} rgba="0.5 0.5 0.5 1" '
            f'contype="0" conaffinity="0"{extra}/>'
        )
        self.surface[name] = surface
        self.roles[role].append(name)
        return self

    def box(self, name: str, lo, hi, surface: str, role: str = "visual", **attrs) -> "Mjcf":
        """An axis-aligned box (in the current body's frame) from its min corner `lo` to its max corner `hi`."""
        centre = [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
        half = [(b - a) / 2 for a, b in zip(lo, hi, strict=True)]
        if min(half) <= 0:
            raise ValueError(f"box {name!r}: empty extent {lo} -> {hi}")
        return self.geom(name, "box", centre, half, surface, role, **attrs)

    def joint(self, name: str, kind: str, axis, *, range_=None, damping: float = 1.0, **attrs) -> "Mjcf":
        r = f' range="{fmt(range_)}"' if range_ is not None else ' limited="false"'
        extra = "".join(f' {k}="{fmt(v)}"' for k, v in attrs.items())
        self.lines.append(f'<joint name="{name}" type="{kind}" axis="{fmt(axis)}"{r} damping="{fmt(damping)}"{extra}/>')
        return self

    def inertial(self, mass: float, diag=(0.01, 0.01, 0.01), pos=(0, 0, 0)) -> "Mjcf":
        self.lines.append(f'<inertial pos="{fmt(pos)}" mass="{fmt(mass)}" diaginertia="{fmt(diag)}"/>')
        return self

    def site(self, name: str, pos, size: float = 0.01) -> "Mjcf":
        self.lines.append(f'<site name="{name}" pos="{fmt(pos)}" size="{fmt(size)}" rgba="0 0 0 0"/>')
        return self

    def raw(self, xml: str) -> "Mjcf":
        self.lines.append(xml)
        return self

    def xml(self) -> str:
        return "\n".join(self.lines)


# Fingertip-object pairs: stiffer and harder than MuJoCo's defaults (0.02 s, 0.9-0.95), so a pinched object
# sinks < 1 mm into the pads instead of centimetres, and condim 4 (torsional friction) so a capsule held across
# its middle does not pivot out of the fingers.
GRASP_SOLREF = (0.004, 1.0)
GRASP_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
GRASP_TORSION_M = 0.01
# Sphere-surface pairs: condim 6 with rolling friction, or a released sphere rolls off a plate for ever.
ROLLING_M = 0.005


def contact_pairs(
    pairs: list[tuple[str, str, float]],
    grasp: frozenset[tuple[str, str]] = frozenset(),
    rolling: frozenset[tuple[str, str]] = frozenset(),
) -> str:
    """`<contact>` with one condim-3 `<pair>` per (geom1, geom2, sliding friction); pairs in `grasp` (finger
    pads x graspable objects) get condim 4 and the GRASP_* contact parameters, pairs in `rolling` condim 6."""

    def pair(a, b, mu):
        if (a, b) in rolling:
            return f'<pair geom1="{a}" geom2="{b}" condim="6" friction="{fmt((mu, mu, 0.005, ROLLING_M, ROLLING_M))}"/>'
        if (a, b) in grasp:
            friction = fmt((mu, mu, GRASP_TORSION_M, 0.0001, 0.0001))
            return (
                f'<pair geom1="{a}" geom2="{b}" condim="4" friction="{friction}"'
                f' solref="{fmt(GRASP_SOLREF)}" solimp="{fmt(GRASP_SOLIMP)}"/>'
            )
        return f'<pair geom1="{a}" geom2="{b}" condim="3" friction="{fmt((mu, mu, 0.005, 0.0001, 0.0001))}"/>'

    body = "\n".join(pair(a, b, mu) for a, b, mu in pairs)
    return f"<contact>\n{body}\n</contact>"
