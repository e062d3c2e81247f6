"""reach: sound set representations and linear reachability (part of the trusted base)."""

__all__: list[str] = []
