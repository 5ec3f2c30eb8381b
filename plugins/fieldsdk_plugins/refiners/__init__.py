"""Built-in refiners. ``none`` passes the initial root through unchanged."""

from __future__ import annotations

from fieldsdk import Refiner, RootEstimate, Sequence, hookimpl


class IdentityRefiner(Refiner):
    """No refinement: the initializer's root is the answer (the geometry-only baseline)."""

    name = "none"

    def refine(self, sequence: Sequence, init: RootEstimate) -> RootEstimate:
        return init


@hookimpl
def register_refiners(register):
    register(IdentityRefiner)
