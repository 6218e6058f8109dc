"""One module per raw format; each exposes ``READER`` (or ``READERS``), see :class:`ingest.model.Reader`."""
