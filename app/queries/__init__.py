"""Every database query of the service, by responsibility.

- ``jobs``: job rows and their events (the supervisor's and the routes' bookkeeping);
- ``metric_writes``: ingest of metric batches (series, points, rollups);
- ``metric_reads``: series summaries, downsampled reads, exports;
- ``datasets``: dataset records;
- ``sweeps``: a sweep's jobs, a group's members and start;
- ``throughput``: the finished runs' measured phases (``app.estimate``'s history).

They take the ``Database`` and know nothing about HTTP.
"""
