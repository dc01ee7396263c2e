"""HTTP routes; thin: they validate, call ``app.service`` / ``app.queries`` and shape replies."""
