"""LoRA as openpi implements it, on the Gemma attention einsums and the GeGLU feed-forward.

Parameter names: `lora_a` / `lora_b` beside an einsum's `w` (lora_a = w's shape with axis -1 replaced by
the rank, lora_b = w's shape with axis -2 replaced by the rank); `gating_einsum_lora_{a,b}` and
`linear_lora_{a,b}` beside the FFN weights. Both factors are initialised N(0, 0.01) (B is not zero).
The einsum path is scaled by alpha / rank (alpha / sqrt(rank) with rsLoRA); the FFN path is not scaled.
"""

import dataclasses
import re

import jax
import jax.numpy as jnp

LORA_LABEL = "L"


@dataclasses.dataclass(frozen=True)
class LoRAConfig:
    rank: int
    alpha: float
    rslora: bool = False
    init_std: float = 0.01

    @property
    def scaling(self) -> float:
        return self.alpha / (self.rank**0.5 if self.rslora else self.rank)

    def initializer(self):
        return jax.nn.initializers.normal(self.init_std)


def lora_equations(eqn: str) -> tuple[str, str]:
    """Splits einsum `eqn` (x, w -> out) into the two LoRA einsums, factoring w's last two axes.

    'BTD,NDH->BTNH' -> ('BTD,NDL->BTNL', 'BTNL,NLH->BTNH'); 'BTNH,NHD->BTD' -> ('BTNH,NHL->BTL', 'BTL,NLD->BTD').
    """
    if LORA_LABEL in eqn:
        raise ValueError(f"einsum {eqn!r} already uses the LoRA label {LORA_LABEL!r}.")
    match = re.fullmatch(r"(.*),(.*)->(.*)", eqn)
    if not match:
        raise ValueError(f"Unsupported einsum equation {eqn!r}.")
    lhs, rhs, out = match.groups()
    a_label, b_label = rhs[-2], rhs[-1]
    a_rhs, a_out = rhs.replace(b_label, LORA_LABEL), out.replace(b_label, LORA_LABEL)
    b_rhs = rhs.replace(a_label, LORA_LABEL)
    return f"{lhs},{a_rhs}->{a_out}", f"{a_out},{b_rhs}->{out}"


def lora_einsum(eqn: str, x: jax.Array, p: dict, cfg: LoRAConfig | None) -> jax.Array:
    """einsum(eqn, x, w) [+ LoRA], computed in x's dtype; p holds `w` (and `lora_a`, `lora_b`)."""
    dtype = x.dtype
    out = jnp.einsum(eqn, x, p["w"].astype(dtype))
    if cfg is not None:
        eqn_a, eqn_b = lora_equations(eqn)
        low = jnp.einsum(eqn_a, x, p["lora_a"].astype(dtype))
        out = out + jnp.einsum(eqn_b, low, p["lora_b"].astype(dtype)) * cfg.scaling
    return out


def lora_shapes(w_shape: tuple[int, ...], rank: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(lora_a, lora_b) shapes for an einsum weight of shape w_shape."""
    return (*w_shape[:-1], rank), (*w_shape[:-2], rank, w_shape[-1])
