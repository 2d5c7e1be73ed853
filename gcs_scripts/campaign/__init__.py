"""Campaigns: thousands to millions of flights from one spec, on the batch core, on a Dask cluster
(docs/campaigns.md).

    python -m gcs_scripts campaign SPEC.toml --out DIR [--scheduler tcp://HOST:8786] [--workers N]
                                   [--chunk N] [--csv]

spec: the spec file and its checks; families: the parameters an axis may sweep; grid: cells and
seeds; flights: a chunk flown on the batch core; measures: a flight's metrics; store: the folder
(chunk files, the table); runner: the Dask execution; report: the summary and figures; cli: the
command.
"""
