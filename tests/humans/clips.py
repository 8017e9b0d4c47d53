from core.humans.outcomes import ClipOutcome


def wipe(*fractions: float) -> list[ClipOutcome]:
    """Wipe clips with the given in-band contact fractions."""
    return [ClipOutcome("wipe", contact_in_band_fraction=f) for f in fractions]


def push(*distances: float) -> list[ClipOutcome]:
    """Push clips with the given final cube-to-target distances."""
    return [ClipOutcome("push", final_distance=d) for d in distances]
