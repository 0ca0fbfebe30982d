"""Executed notebooks are stored without run-specific metadata (a rerun with the same results
writes the same bytes), and the repository refers to nothing outside itself."""

import json
import subprocess
from pathlib import Path

import nbformat
import pytest

from mavca import pipeline

ROOT = Path(__file__).resolve().parent.parent
EXECUTED = sorted((ROOT / "notebooks" / "executed").rglob("*.ipynb"))


def test_printed_paths_become_relative(tmp_path):
    """A warning printed by the library names the file it came from: stored, it names it from
    the repository's root, and a cell's temporary file is "<cell>"."""
    nb = nbformat.v4.new_notebook()
    text = (
        f"{ROOT}/mavca/sweep.py:198: UserWarning: flying them again\n"
        "/tmp/ipykernel_18372/3872659775.py:4: UserWarning: again\n"
    )
    cell = nbformat.v4.new_code_cell("x = 1")
    cell.outputs = [nbformat.v4.new_output("stream", name="stderr", text=text)]
    nb.cells = [cell]
    path = tmp_path / "nb.ipynb"
    nbformat.write(nb, str(path))
    pipeline.strip_volatile(path)
    out = nbformat.read(str(path), as_version=4).cells[0].outputs[0].text
    assert out == (
        "mavca/sweep.py:198: UserWarning: flying them again\n<cell>:4: UserWarning: again\n"
    )


def volatile_keys(nb: dict) -> list[str]:
    """Where a notebook still holds run-specific metadata (empty when clean)."""
    found = [f"metadata.papermill.{k}" for k in pipeline.VOLATILE_PAPERMILL
             if k in nb["metadata"].get("papermill", {})]  # fmt: skip
    found += ["metadata.widgets"] if "widgets" in nb["metadata"] else []
    for i, cell in enumerate(nb["cells"]):
        meta = cell.get("metadata", {})
        found += [f"cells[{i}].metadata.execution"] if "execution" in meta else []
        found += [f"cells[{i}].metadata.papermill.{k}" for k in pipeline.VOLATILE_PAPERMILL
                  if k in meta.get("papermill", {})]  # fmt: skip
        found += [f"cells[{i}] widget output" for o in cell.get("outputs", [])
                  if pipeline.WIDGET_VIEW in o.get("data", {})]  # fmt: skip
    return found


@pytest.mark.slow
def test_two_runs_write_the_same_bytes_once_stripped(tmp_path):
    import papermill as pm

    source = nbformat.v4.new_notebook()
    source.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                     "language": "python"}  # fmt: skip
    source.cells = [
        nbformat.v4.new_code_cell("n = 3", metadata={"tags": ["parameters"]}),
        nbformat.v4.new_code_cell(
            "from tqdm.auto import tqdm\nfor _ in tqdm(range(n)):\n    pass\nprint(n * n)"
        ),
    ]
    nbformat.write(source, tmp_path / "source.ipynb")
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}.ipynb"
        pm.execute_notebook(str(tmp_path / "source.ipynb"), str(out), parameters={"n": 4},
                            kernel_name="python3", progress_bar=False)  # fmt: skip
        raw = json.loads(out.read_text())
        assert volatile_keys(raw)  # papermill did record times: the test can fail
        pipeline.strip_volatile(out)
        runs.append(out.read_bytes())
    assert runs[0] == runs[1]
    nb = json.loads(runs[0])
    assert volatile_keys(nb) == []
    assert nb["metadata"]["papermill"]["parameters"] == {"n": 4}  # parameters are kept
    assert "".join(nb["cells"][-1]["outputs"][-1]["text"]) == "16\n"  # so are the outputs
    pipeline.strip_volatile(tmp_path / "run0.ipynb")  # idempotent
    assert (tmp_path / "run0.ipynb").read_bytes() == runs[0]


@pytest.mark.parametrize("path", EXECUTED, ids=[p.name for p in EXECUTED])
def test_committed_executed_notebooks_are_stripped(path):
    assert volatile_keys(json.loads(path.read_text())) == []


def tracked_text_files() -> list[Path]:
    """The repository's own text files (git's list when there is one, else a walk)."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()  # fmt: skip
        files = [ROOT / f for f in out]
    except (OSError, subprocess.CalledProcessError):
        skip = {".venv", ".git", "runs", "data"}
        files = [p for p in ROOT.rglob("*") if not skip & set(p.relative_to(ROOT).parts)]
    suffixes = {".py", ".md", ".yaml", ".yml", ".ipynb", ".sh", ".toml", ".txt", ".cfg"}
    return [f for f in files if f.is_file() and f.suffix in suffixes]


def test_nothing_refers_outside_the_repository():
    this = Path(__file__).resolve()
    offenders = []
    for f in tracked_text_files():
        if f.resolve() == this:
            continue
        text = f.read_text(errors="replace")
        for needle in ("SPEC.md", "SPEC §", "/work/", "shared/paper"):
            if needle in text:
                offenders.append(f"{f.relative_to(ROOT)}: {needle!r}")
    assert offenders == []


@pytest.mark.parametrize("stage", pipeline.STAGES)
def test_every_source_cell_has_an_id(stage):
    """A cell without an id gets a random one at each execution, so the executed notebook of a
    clean checkout would differ from the committed one."""
    cells = json.loads((ROOT / "notebooks" / f"{stage}.ipynb").read_text())["cells"]
    assert [i for i, cell in enumerate(cells) if "id" not in cell] == []
