"""Private helpers shared by every layer: atomic file writes and robust image reading."""
