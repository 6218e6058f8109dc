"""CAN bus logs: frame parsers and vectorised DBC decoding."""
