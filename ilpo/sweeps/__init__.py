"""The paper's protocol as sweeps: the sweep config and its expansion into groups
(``config``), the members' records and their aggregates (``aggregation``), and the runner of
``ilpo sweep`` (``runner``)."""
