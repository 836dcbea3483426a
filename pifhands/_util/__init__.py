"""Private helpers shared by every layer: atomic file writes, robust image reading, and the one
artefact format every file pifhands writes is in (`artefact`: kind, format version, meta, payload)."""
