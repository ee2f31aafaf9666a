"""Wire schemas, split by direction: :mod:`.scenario` (what clients send) and
:mod:`.responses` (what the service returns)."""
