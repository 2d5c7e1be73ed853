"""A real Dask cluster in miniature: a `dask scheduler` and two `dask worker` processes on
loopback, started and stopped here. The command line flown on it gives the LocalCluster's table,
and so does a run during which one worker is killed."""
import subprocess
import sys
import textwrap

import pytest

from gcs_scripts.campaign import loopback, runner, store
from support.processes import port_free
from gcs_scripts.campaign.spec import load_spec

TIMEOUT_S = 180
SPEC = """
[scenario]
name = "circle"
frames = 100
[params]
WIND_ENABLE = 1
[[axis]]
name = "WIND_SIGMA"
values = [0.04, 0.2]
[[axis]]
name = "INIT_Z"
values = [1.2, 1.5]
[seeds]
per_cell = 8
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """(spec path, the table bytes a threads LocalCluster makes of it)."""
    from dask.distributed import Client, LocalCluster
    folder = tmp_path_factory.mktemp("campaign")
    path = folder / "spec.toml"
    path.write_text(textwrap.dedent(SPEC))
    spec = load_spec(path)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        runner.run(spec, folder / "local", client, 32, progress=False)
    store.assemble(folder / "local", spec, csv=True)
    return path, folder / "local"


def _port_free(address: str) -> bool:
    """Nothing listens on the address's port any more (connections in TIME_WAIT may remain, as
    after any server: SO_REUSEADDR binds past them, as a new scheduler would)."""
    return port_free(int(address.rsplit(":", 1)[1]))


def test_the_command_on_a_real_scheduler_gives_the_local_table(tmp_path, reference):
    path, local = reference
    with loopback.cluster(2) as c:
        r = subprocess.run([sys.executable, "-m", "gcs_scripts", "campaign", str(path), "--out", str(tmp_path / "out"),
                            "--scheduler", c.address, "--chunk", "5", "--csv"],
                           capture_output=True, text=True, timeout=TIMEOUT_S)
        assert r.returncode == 0, r.stderr
        assert "32 flights (4 cells x 8 seeds); flown now 32 on 2 workers" in r.stdout
        assert all(w.poll() is None for w in c.workers)
    assert _port_free(c.address)
    for name in (store.TABLE, store.CSV):
        assert (tmp_path / "out" / name).read_bytes() == (local / name).read_bytes()
    assert (tmp_path / "out" / "summary.md").exists() and (tmp_path / "out" / "figures" / "cdf_rms_m.png").exists()


def test_a_worker_killed_mid_campaign_costs_nothing_but_its_task(tmp_path, reference):
    from dask.distributed import Client
    path, local = reference
    spec = load_spec(path)
    with loopback.cluster(2) as c, Client(c.address, timeout="30s") as client:
        victim = c.workers[0]

        def kill_on_first(lo, hi):
            if victim.poll() is None:
                victim.kill()
                victim.wait(timeout=30)
        outcome = runner.run(spec, tmp_path / "out", client, 2, progress=False, on_chunk=kill_on_first)
        assert outcome.flown == 32 and victim.returncode is not None
        assert len(client.scheduler_info()["workers"]) == 1
    assert _port_free(c.address)
    store.assemble(tmp_path / "out", spec, csv=False)
    assert (tmp_path / "out" / store.TABLE).read_bytes() == (local / store.TABLE).read_bytes()
