"""Low-level input and output that knows nothing about networks: atomic writes
(:mod:`~pnsmpc.io.atomic`) and the native-stdout silencer (:mod:`~pnsmpc.io.native`)."""
