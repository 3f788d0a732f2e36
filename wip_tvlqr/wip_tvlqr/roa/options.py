"""Settings of the SOS programs of the ROA certificates (eqs. 37-39)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RoaOptions:
    """Settings of the SOS programs (eqs. 37-39).

    Attributes:
        taylor_degree: degree of the Taylor polynomial f^ (eq. 38); 3 is typical.
        multiplier_degree: degree of N (eq. 39) and of the funnel multipliers L_k (even).
        eps: strictness margin, ``-dV/dt >= eps V`` in the certified set.
        method: ``"alternation"`` (section V) or ``"bisection"`` for the fixed-point problem.
        rel_tol: relative tolerance on rho (alternation stop / bisection width).
        max_iter: iteration cap of the alternation or bisection.
        rho_max: upper cap on rho (a globally stable f^ would otherwise be unbounded).
        u_max: optional input bounds ``|u_i| <= u_max_i`` (None: not accounted for).
        extrapolate: in the alternation, try the fix-rho step at the extrapolated level
            ``2 rho_k - rho_{k-1}`` first (fewer iterations; the level is only accepted when
            certified there).
    """

    taylor_degree: int = 3
    multiplier_degree: int = 2
    eps: float = 1e-6
    method: str = "alternation"
    rel_tol: float = 1e-4
    max_iter: int = 60
    rho_max: float = 1e4
    u_max: tuple[float, ...] | None = None
    extrapolate: bool = True

    def __post_init__(self) -> None:
        """Validate the settings."""
        if self.multiplier_degree % 2 or self.multiplier_degree < 2:
            raise ValueError("multiplier_degree must be even and >= 2")
        if self.taylor_degree < 1:
            raise ValueError("taylor_degree must be >= 1")
        if self.method not in ("alternation", "bisection"):
            raise ValueError(f"unknown method {self.method!r}")
