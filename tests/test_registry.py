"""The HDF5 registry: round trip, refusal of foreign/corrupt/newer files, atomic writes under SIGKILL."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from fbconstrain.cli.app import app
from fbconstrain.errors import RegistryError
from fbconstrain.registry import SCHEMA_VERSION, Registry, read_header


def _write(reg, domain="walker", payload=3, **kw):
    with reg.create("result", domain=domain, spec={"a": 1}, seed=7, inputs=["ds-x"], meta={"m": 2}, **kw) as w:
        w.file["x"] = np.arange(payload)
        w.meta["late"] = "yes"
    return w.id


def test_round_trip_and_listing(tmp_path):
    reg = Registry(tmp_path)
    first = _write(reg)
    second = _write(reg, domain="point_mass_maze")
    e = reg.resolve(first)
    assert (e.kind, e.domain, e.seed, e.inputs, e.spec) == ("result", "walker", 7, ["ds-x"], {"a": 1})
    assert e.meta == {"m": 2, "late": "yes"} and e.schema_version == SCHEMA_VERSION
    assert [x.id for x in reg.list("result")] == [first, second]
    assert reg.latest("result", "point_mass_maze").id == second
    assert second.startswith("res-maze-")
    with reg.open(first) as f:
        np.testing.assert_array_equal(f["x"][()], np.arange(3))
    reg.rm(first)
    assert [x.id for x in reg.list()] == [second]
    with pytest.raises(RegistryError):
        reg.resolve(first)


def test_failed_write_leaves_nothing(tmp_path):
    reg = Registry(tmp_path)
    with pytest.raises(ZeroDivisionError):
        with reg.create("model", domain="walker") as w:
            w.file["x"] = np.zeros(10)
            1 / 0
    assert list((tmp_path / "models").iterdir()) == []


def test_refuses_foreign_corrupt_and_newer(tmp_path):
    reg = Registry(tmp_path)
    folder = tmp_path / "models"
    folder.mkdir(parents=True)
    with h5py.File(folder / "foreign.h5", "w") as f:
        f["data"] = np.zeros(3)
    (folder / "corrupt.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(200))
    newer = _write(reg)
    path = reg.resolve(newer).path
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    for name, word in (("foreign", "foreign"), ("corrupt", "corrupt")):
        with pytest.raises(RegistryError, match=word):
            read_header(folder / f"{name}.h5")
    with pytest.raises(RegistryError, match="newer"):
        reg.resolve(newer)
    entries, problems = reg.scan()
    assert entries == [] and len(problems) == 3
    result = CliRunner().invoke(app, ["registry", "show", "corrupt", "--registry", str(tmp_path)])
    assert result.exit_code == 2
    assert "corrupt" in result.output and "Traceback" not in result.output


WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from fbconstrain.registry import Registry
    reg = Registry(sys.argv[1])
    with reg.create("dataset", domain="walker") as w:
        for i in range(10_000):
            w.file[f"chunk{i}"] = np.random.rand(1000)
            if i == 5:
                print("writing", flush=True)
            time.sleep(0.001)
    """
)


def test_sigkill_mid_write_leaves_only_whole_objects(tmp_path):
    reg = Registry(tmp_path)
    whole = _write(reg)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    entries, problems = reg.scan()
    assert [e.id for e in entries] == [whole] and problems == []
    assert len(reg.stale_temporaries()) == 1  # hidden, ignored, and removable
    result = CliRunner().invoke(app, ["registry", "clean", "--registry", str(tmp_path)])
    assert result.exit_code == 0 and reg.stale_temporaries() == []


def test_cli_list_and_show_json(tmp_path):
    import json

    reg = Registry(tmp_path)
    rid = _write(reg)
    runner = CliRunner()
    out = runner.invoke(app, ["registry", "list", "--registry", str(tmp_path), "--json"])
    assert out.exit_code == 0
    assert [o["id"] for o in json.loads(out.stdout)["objects"]] == [rid]
    out = runner.invoke(app, ["registry", "show", rid, "--registry", str(tmp_path), "--json"])
    assert json.loads(out.stdout)["arrays"] == {"x": [3]}
    out = runner.invoke(app, ["registry", "show", "nope", "--registry", str(tmp_path)])
    assert out.exit_code == 2 and "no object" in out.output


def test_copy_under_new_id_keeps_provenance(tmp_path):
    src, dst = Registry(tmp_path / "a"), Registry(tmp_path / "b")
    rid = _write(src)
    (src.path_for("result", rid).parent / f"{rid}.metrics.csv").write_text("step\n1\n")
    result = CliRunner().invoke(app, ["registry", "cp", rid, "res-shipped-v1", "--to", str(tmp_path / "b"),
                                      "--registry", str(tmp_path / "a")])
    assert result.exit_code == 0, result.output
    e = dst.resolve("res-shipped-v1")
    assert e.inputs == ["ds-x"] and e.meta["late"] == "yes"
    assert (dst.folder("result") / "res-shipped-v1.metrics.csv").read_text() == "step\n1\n"
    again = CliRunner().invoke(app, ["registry", "cp", rid, "res-shipped-v1", "--to", str(tmp_path / "b"),
                                     "--registry", str(tmp_path / "a")])
    assert again.exit_code == 2 and "already exists" in again.output


def test_registry_root_that_is_a_file_is_refused(tmp_path):
    afile = tmp_path / "not-a-folder"
    afile.write_text("x")
    runner = CliRunner()
    for args, env in ((["registry", "list", "--registry", str(afile)], {}),
                      (["registry", "list"], {"FBC_HOME": str(afile)})):
        out = runner.invoke(app, args, env=env)
        assert out.exit_code == 2 and "is a file" in out.output and len(out.output.strip().splitlines()) == 1


def test_ids_and_task_names_never_wrap_at_80_columns(tmp_path):
    """What users copy (task names, object ids) stays on one line in a narrow terminal or a pipe."""
    from fbconstrain.envs import all_tasks

    reg = Registry(tmp_path)
    rid = _write(reg)
    runner = CliRunner()
    env = {"COLUMNS": "80"}
    out = runner.invoke(app, ["tasks"], env=env)
    assert out.exit_code == 0
    for t in all_tasks():
        assert t.name in out.output
    out = runner.invoke(app, ["registry", "list", "--registry", str(tmp_path)], env=env)
    assert out.exit_code == 0 and rid in out.output


def test_an_object_written_meanwhile_by_another_process_is_never_replaced(tmp_path):
    """Two writers of one id (sweep workers on a shared registry): the second commit is refused, the first kept."""
    reg = Registry(tmp_path)
    with pytest.raises(RegistryError, match="written by another process"):
        with reg.create("result", domain="maze", id="res-maze-20261218-000000-abcd", meta={"who": "second"}) as w:
            with reg.create("result", domain="maze", id=w.id, meta={"who": "first"}):
                pass  # the other process commits first
    assert reg.resolve("res-maze-20261218-000000-abcd").meta == {"who": "first"}
    assert reg.stale_temporaries() == []
