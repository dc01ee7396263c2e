"""The paper's protocol as sweeps: the sweep config, its expansion into groups, the members'
records and their aggregates, and the runner of ``ilpo sweep`` (``runner``)."""
