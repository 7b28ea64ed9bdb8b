"""Property-based tests at sgdt's input boundaries (hypothesis): files, plans and texts nobody
thought of. Whatever comes in, the outcome is a result or an sgdt error with its documented exit
status and a message naming the file (and the line, where there is one): never a traceback,
never a broken plan judged valid (the independent STRIPS interpreter is the judge)."""

from __future__ import annotations

import json
import math
import tempfile
import zlib
from pathlib import Path

import numpy as np
import torch
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reference_strips import judge
from sgdt.data import domain_path
from sgdt.errors import EXIT_INPUT, EXIT_RESOURCE, EXIT_UNSUPPORTED, SgdtError
from sgdt.symbolic.pddl import load_task
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.symbolic.validate import validate

SPEC = generate("sandwich", items=5, seed=7)
DOMAIN = domain_path("sandwich-making").read_bytes()
PROBLEM = SPEC.to_pddl().encode()
PLAN = (canonical_plan(SPEC).text() + "\n").encode()
TASK = load_task(domain_path("sandwich-making"), SPEC.to_pddl())
FUZZ = settings(max_examples=100, deadline=None, derandomize=True,  # the same cases every run
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NAMES = st.text(st.characters(min_codepoint=0xA1, max_codepoint=0x2FFF,
                              blacklist_categories=("Cs", "Zs", "Zl", "Zp", "Cc")),
                min_size=1, max_size=6)


@st.composite
def mangled(draw, data: bytes) -> bytes:
    """``data`` with one to three edits: bits flipped, cut short, a parenthesis dropped or
    added, binary junk, a line repeated or two lines swapped, a name made non-ASCII, emptied."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["flip", "truncate", "drop_paren", "add_paren", "binary",
                                     "dup_line", "swap_lines", "non_ascii", "empty"]))
        n = len(out)
        if kind == "flip" and n:
            i = draw(st.integers(0, n - 1))
            out[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "truncate":
            out = out[:draw(st.integers(0, n))]
        elif kind in ("drop_paren", "add_paren"):
            where = [i for i, b in enumerate(out) if b in b"()"]
            if kind == "drop_paren" and where:
                del out[draw(st.sampled_from(where))]
            else:
                out.insert(draw(st.integers(0, n)), draw(st.sampled_from(b"()")))
        elif kind == "binary":
            i = draw(st.integers(0, n))
            out[i:i] = draw(st.binary(min_size=1, max_size=12))
        elif kind in ("dup_line", "swap_lines"):
            lines = bytes(out).split(b"\n")
            i, j = (draw(st.integers(0, len(lines) - 1)) for _ in range(2))
            if kind == "dup_line":
                lines[i:i] = [lines[i]] * draw(st.integers(1, 50))
            else:
                lines[i], lines[j] = lines[j], lines[i]
            out = bytearray(b"\n".join(lines))
        elif kind == "non_ascii":
            words = sorted(set(w for w in bytes(out).split() if w.isalpha() and len(w) > 3))
            if words:
                word = draw(st.sampled_from(words))
                out = bytearray(bytes(out).replace(word, draw(NAMES).encode("utf-8")))
        elif kind == "empty":
            out = bytearray()
    return bytes(out)


def _check_error(exc: SgdtError, files: dict[str, bytes]) -> None:
    """A refusal names one of the files (and a line inside it) and has an input status."""
    assert exc.exit_code in (EXIT_INPUT, EXIT_UNSUPPORTED), exc
    assert exc.source in files, f"{exc!s} names no input file"
    assert str(exc).startswith(exc.source)
    if exc.line is not None:
        assert 1 <= exc.line <= files[exc.source].count(b"\n") + 1, exc


def _judge_agrees(task, steps) -> None:
    plan = [(s.action.lower(), tuple(a.lower() for a in s.args)) for s in steps]
    valid, failed = judge(task.domain_text, task.problem_text, plan)
    assert valid, f"judged valid, but the reference interpreter fails step {failed}"


def _run(domain: bytes, problem: bytes, plan: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for name, data in (("domain.pddl", domain), ("problem.pddl", problem),
                           ("plan.txt", plan)):
            (Path(tmp) / name).write_bytes(data)
            files[str(Path(tmp) / name)] = data
        d, p, pl = (str(Path(tmp) / n) for n in ("domain.pddl", "problem.pddl", "plan.txt"))
        try:
            # the unmangled pair parses once (a plan's examples share it)
            task = TASK if (domain, problem) == (DOMAIN, PROBLEM) else load_task(d, p)
            from sgdt.symbolic.pddl import read_text

            verdict = validate(task, *read_text(Path(pl), "plan"))
        except SgdtError as exc:
            _check_error(exc, files)
            code = exc.exit_code
        else:
            if verdict.valid:
                from sgdt.symbolic.plan import parse_plan

                _judge_agrees(task, parse_plan(read_text(Path(pl), "plan")[0], task, pl))
            code = 0 if verdict.valid else 1
        if zlib.crc32(domain + problem + plan) % 3 == 0:  # a third, to keep the suite short
            from sgdt.cli import main  # the CLI gives the same status, in-process

            assert main(["validate", d, p, pl]) == code


@FUZZ
@given(mangled(DOMAIN))
def test_mangled_domain(domain):
    _run(domain, PROBLEM, PLAN)


@FUZZ
@given(mangled(PROBLEM))
def test_mangled_problem(problem):
    _run(DOMAIN, problem, PLAN)


@settings(FUZZ, max_examples=150)
@given(mangled(PLAN))
def test_mangled_plan(plan):
    _run(DOMAIN, PROBLEM, plan)


def test_very_large_inputs_are_refused_before_they_are_read(tmp_path):
    from sgdt.cli import main
    from sgdt.symbolic.pddl import MAX_TEXT_BYTES

    big = tmp_path / "huge.pddl"
    with open(big, "wb") as f:  # sparse: no disk or memory is spent making it
        f.truncate(MAX_TEXT_BYTES + 1)
    (tmp_path / "p.pddl").write_bytes(PROBLEM)
    (tmp_path / "plan").write_bytes(PLAN)
    with pytest.raises(SgdtError, match="MB") as info:
        load_task(big, tmp_path / "p.pddl")
    assert info.value.source == str(big)
    assert main(["validate", str(big), str(tmp_path / "p.pddl"), str(tmp_path / "plan")]) == 2
    # large but allowed: a plan of 20,000 repeated lines is judged (invalid), not choked on
    (tmp_path / "long").write_bytes(PLAN * 2000)
    assert main(["validate", str(domain_path("sandwich-making")), str(tmp_path / "p.pddl"),
                 str(tmp_path / "long")]) == 1


# --- the LLM's text -------------------------------------------------------------------------


@settings(FUZZ, max_examples=200)
@given(st.one_of(st.text(max_size=400),
                 mangled(PLAN).map(lambda b: b.decode("utf-8", "replace"))))
def test_llm_text_parser_never_raises_and_names_only_known_things(text):
    from sgdt.planner.parse import parse_llm_plan

    parsed = parse_llm_plan(text, TASK)
    if parsed.ok:
        for step in parsed.steps:
            assert TASK.action(step.action) is not None
            assert all(TASK.object(a) is not None for a in step.args)
    else:
        assert parsed.reason()


# --- the problem generator ------------------------------------------------------------------

@settings(FUZZ, max_examples=60)
@given(task=st.sampled_from(["sandwich", "grocery", "salad", ""]),
       items=st.one_of(st.integers(-3, 12), st.none()), change=st.integers(-2, 9),
       seed=st.integers(-5, 2**40))
def test_generator_options(task, items, change, seed):
    from sgdt.cli import main

    args = ["problem", task, "--seed", str(seed), "--change", str(change)]
    if items is not None:
        args += ["--items", str(items)]
    try:
        kwargs = {"items": items} if task == "sandwich" and items is not None else {}
        spec = generate(task, seed=seed, change=change, **kwargs) if change else \
            generate(task, seed=seed, **kwargs)
    except SgdtError as exc:
        assert exc.exit_code == EXIT_INPUT and str(exc)
        assert main(args) == EXIT_INPUT
        return
    task_ = load_task(None, spec.to_pddl())  # what it writes parses ...
    # ... and is solvable
    _judge_agrees(task_, [s for s in _steps(task_, canonical_plan(spec).verbs())])


def _steps(task, lines):
    from sgdt.symbolic.plan import parse_plan

    return parse_plan("\n".join(lines), task)


# --- env.step -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def env():
    from sgdt.sim.env import CollabEnv

    e = CollabEnv(task="sandwich", items=5)
    e.reset(seed=0)
    yield e
    e.close()


WILD = st.floats(allow_nan=True, allow_infinity=True, width=32)


@pytest.mark.sim
@settings(FUZZ, max_examples=60)
@given(st.one_of(
    st.lists(WILD, min_size=6, max_size=6).map(lambda v: np.array(v, np.float32)),
    st.lists(st.floats(-1e30, 1e30), min_size=6, max_size=6).map(np.array),
    st.lists(WILD, min_size=0, max_size=9).filter(lambda v: len(v) != 6).map(np.array),
    st.sampled_from([None, "up", [[0.0] * 6], np.zeros((2, 6))])))
def test_env_step_takes_any_action(env, action):
    from sgdt.errors import InputError

    before = env.steps if hasattr(env, "steps") else None
    try:
        obs, reward, terminated, truncated, info = env.step(action)
    except InputError as exc:
        assert "action" in str(exc)
        shape = np.shape(action) if action is not None and not isinstance(action, str) else ()
        assert shape != (6,) or isinstance(action, str)
        return
    assert env.observation_space.contains(obs) and np.isfinite(obs).all()
    assert math.isfinite(reward)
    if terminated or truncated:
        env.reset(seed=0)
    del before


# --- checkpoint, dataset and adapter loaders --------------------------------------------------

CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "default"


@st.composite
def edited_config(draw) -> dict:
    cfg = json.loads((CHECKPOINT / "config.json").read_text())
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(sorted(cfg) + ["extra"]))
        cfg[key] = draw(st.one_of(st.integers(-10, 10**12), st.floats(allow_nan=True),
                                  st.booleans(), st.none(), st.text(max_size=5),
                                  st.lists(st.integers(), max_size=2)))
    return cfg


@settings(FUZZ, max_examples=80)
@given(st.one_of(edited_config().map(lambda c: ("config", json.dumps(c).encode())),
                 mangled((CHECKPOINT / "config.json").read_bytes()).map(lambda b: ("config", b)),
                 st.integers(0, 400_000).map(lambda n: ("weights", n)),
                 st.sampled_from([("swap", 0), ("weights-from-optimizer", 0)])))
def test_damaged_checkpoints_are_refused_by_name(case):
    import shutil

    from sgdt.gcdt.train import load_model

    kind, value = case
    with tempfile.TemporaryDirectory() as tmp:
        ck = Path(tmp) / "ck"
        shutil.copytree(CHECKPOINT, ck)
        if kind == "config":
            (ck / "config.json").write_bytes(value)
        elif kind == "weights":  # cut short at byte ``value``
            data = (ck / "model.safetensors").read_bytes()
            (ck / "model.safetensors").write_bytes(data[:value % len(data)])
        elif kind == "swap":
            a, b = (ck / "config.json").read_bytes(), (ck / "model.safetensors").read_bytes()
            (ck / "config.json").write_bytes(b)
            (ck / "model.safetensors").write_bytes(a)
        else:
            (ck / "model.safetensors").write_bytes((ck / "training.json").read_bytes())
        try:
            model = load_model(ck)
        except SgdtError as exc:
            assert exc.exit_code == EXIT_RESOURCE
            assert exc.source in (str(ck / "config.json"), str(ck / "model.safetensors")), exc
            return
        # it loaded: the weights are the shipped ones (sizes that disagree with them are
        # refused above); scalar fields such as use_goals or rtg_scale are taken as written
        shipped = load_model(CHECKPOINT).state_dict()
        assert all(torch.equal(v, shipped[k]) for k, v in model.state_dict().items())


def test_a_config_that_would_not_fit_in_memory_is_refused_before_allocating(tmp_path):
    import resource
    import shutil

    from sgdt.gcdt.train import load_model

    ck = tmp_path / "ck"
    shutil.copytree(CHECKPOINT, ck)
    cfg = json.loads((ck / "config.json").read_text())
    cfg.update(n_embd=65536, n_layer=1024, n_head=4)  # about 200 TB of weights
    (ck / "config.json").write_text(json.dumps(cfg))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(SgdtError, match="GiB") as info:
        load_model(ck)
    assert info.value.source == str(ck / "config.json")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 50_000  # kB


@settings(FUZZ, max_examples=40)
@given(st.one_of(st.integers(0, 10**7).map(lambda n: ("cut", n)),
                 st.tuples(st.integers(0, 10**7), st.integers(1, 255)).map(
                     lambda t: ("flip", t))),
       st.booleans())
def test_damaged_adapters_are_refused_by_name(case, with_record):
    """A cut or a flipped byte anywhere: the header check or, with distill-planner's
    training.json beside it, the recorded sha256 refuses it (a flip in the weights alone
    would otherwise load and plan with garbage)."""
    import shutil

    from sgdt.planner.adapter import read_adapter

    shipped = Path(__file__).resolve().parents[2] / "checkpoints" / "planner-lora"
    data = bytearray((shipped / "adapter.gguf").read_bytes())
    kind, value = case
    if kind == "cut":
        data = data[:value % len(data)]
    else:
        at, bits = value
        data[at % len(data)] ^= bits
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "adapter.gguf"
        path.write_bytes(bytes(data))
        if with_record:
            shutil.copy(shipped / "training.json", Path(tmp) / "training.json")
        try:
            info = read_adapter(path)
        except SgdtError as exc:
            assert exc.exit_code == EXIT_RESOURCE and exc.source == str(path), exc
            return
        assert not with_record, "a damaged adapter passed its recorded sha256"
        assert kind == "flip" and info.base_sha256  # a flip in the weights, unrecorded


def test_the_shipped_adapter_reads():
    from sgdt.planner.adapter import read_adapter

    info = read_adapter(Path(__file__).resolve().parents[2] / "checkpoints" / "planner-lora")
    assert info.rank == 16 and info.tensors == 18 * 7 * 2


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    from sgdt.gcdt.dataset import collect

    root = tmp_path_factory.mktemp("ds") / "d"
    collect("sandwich", 5, 1, 3, 0.0, root, workers=1)
    return root


def _dataset_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


@pytest.mark.sim
@settings(FUZZ, max_examples=25)
@given(which=st.integers(0, 10), edit=st.sampled_from(["cut", "flip", "json"]),
       at=st.integers(0, 10**6), bits=st.integers(1, 255))
def test_damaged_datasets_are_refused_by_name(small_dataset, which, edit, at, bits):
    """The HDF5 file, Minari's metadata or sgdt's side file cut, flipped or hand-edited: load
    names the dataset, or (a flip that changes no byte it reads) loads the same steps."""
    import shutil
    import subprocess
    import sys

    from sgdt.gcdt.dataset import load

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "d"
        shutil.copytree(small_dataset, root)
        files = _dataset_files(root)
        target = files[which % len(files)]
        data = bytearray(target.read_bytes())
        if edit == "cut":
            data = data[:at % max(1, len(data))]
        elif edit == "flip" and data:
            data[at % len(data)] ^= bits
        else:
            data = json.dumps({"sha256": bits, "items": "five", "task": None}).encode()
        target.write_bytes(bytes(data))
        # in a child process: a corrupt HDF5 file must not take the caller down either
        code = ("import sys; from sgdt.gcdt.dataset import load; from sgdt.errors import "
                "SgdtError\ntry:\n    print(load(sys.argv[1]).steps)\nexcept SgdtError as e:\n"
                "    print('ERR', e.exit_code, e)")
        proc = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 0, (target.name, edit, proc.stderr[-2000:])
        out = proc.stdout.strip().splitlines()[-1]
        if out.startswith("ERR"):
            assert out.startswith(f"ERR {EXIT_RESOURCE} ") and str(root) in out, out
        else:
            assert int(out) == load(small_dataset).steps
