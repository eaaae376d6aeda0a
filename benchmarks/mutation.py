"""Mutation testing of the rules (issue 21): cosmic-ray mutates one module at a time and runs the
smallest test selection that covers it; a mutant that leaves every test green "survives".

    nice -n 15 env OMP_NUM_THREADS=1 python benchmarks/mutation.py MODULE [MODULE ...]
        [--tests tests/test_a.py ...] [--timeout 120] [--keep DIR] [--all-operators] [--sample N --seed S]
        [--minutes M] [--recheck] [--conftest]
    python benchmarks/mutation.py --list          # the modules and their default test files

Not in CI (slow: one pytest run per mutant). Needs the `mutation` extra (pip install -e '.[mutation]').

Each run works in a scratch copy of the tracked tree (your checkout is never mutated), with the mapped
packages (corruptions/, cli/, reports/) linked under rctad/ and the copy first on PYTHONPATH, so that
`import rctad.corruptions` reads the mutated file. The operator set is focused (one alternative per
operator, as mutmut does, instead of cosmic-ray's all-pairs): numbers +/- 1, each comparison to its
boundary twin and to its negation, + <-> -, * <-> /, and/or, True/False, `not` added or dropped, zero
loop iterations, break/continue, exception types; `--all-operators` runs cosmic-ray's full set.
`--sample N` runs a seeded uniform sample of N mutants of each module (a score estimate where the full
set takes hours on a shared machine); `--keep DIR` keeps the sessions: a rerun with the same DIR
resumes, and with `--recheck` also runs its survivors again against the current test files. Prints the
score (killed / total; a timeout counts as killed, as in cosmic-ray) and every survivor with its diff.
docs/mutation.md records the scores and why each survivor is accepted.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RULES = ["tests/evaluation/test_rules_planning.py", "tests/evaluation/test_rules_robustness.py", "tests/corruptions/test_rules_corruptions.py",
         "tests/model/test_rules_rca.py", "tests/train/test_rules_checkpoint.py", "tests/evaluation/test_rules_eval.py",
         "tests/evaluation/test_rules_mapping.py", "tests/evaluation/test_rules_motion.py", "tests/evaluation/test_rules_detection.py",
         "tests/evaluation/test_rules_protocols.py", "tests/model/test_rules_cues.py", "tests/corruptions/test_rules_corruption_families.py",
         "tests/corruptions/test_rules_alignment.py", "tests/corruptions/test_rules_delivery.py", "tests/corruptions/test_rules_robobev.py",
         "tests/corruptions/test_rules_faults.py"]

# module -> the fast test files that cover it (the rule tests need no conftest: runs use --noconftest)
MODULES = {
    "rctad/evaluation/planning.py": ["tests/evaluation/test_rules_planning.py"],
    "rctad/evaluation/robustness.py": ["tests/evaluation/test_rules_robustness.py"],
    "rctad/evaluation/segmentation.py": ["tests/evaluation/test_rules_eval.py"],
    "rctad/evaluation/seg_threshold.py": ["tests/evaluation/test_seg_threshold.py"],
    "rctad/evaluation/mapping.py": ["tests/evaluation/test_rules_mapping.py"],
    "rctad/evaluation/motion.py": ["tests/evaluation/test_rules_motion.py"],
    "rctad/evaluation/detection.py": ["tests/evaluation/test_rules_detection.py"],
    "rctad/evaluation/tracking.py": ["tests/evaluation/test_rules_detection.py"],
    "rctad/evaluation/protocols/common.py": ["tests/evaluation/test_rules_protocols.py"],
    "corruptions/schedule.py": ["tests/corruptions/test_rules_corruptions.py"],
    "corruptions/sensor.py": ["tests/corruptions/test_rules_corruptions.py"],
    "corruptions/registry.py": ["tests/corruptions/test_rules_corruptions.py", "tests/corruptions/test_fuzz.py"],
    **{f"corruptions/{family}.py": ["tests/corruptions/test_rules_corruption_families.py", "tests/corruptions/test_rules_corruptions.py"]
       for family in ("blur", "noise", "exposure", "weather", "occlusion")},
    "corruptions/alignment.py": ["tests/corruptions/test_rules_alignment.py", "tests/corruptions/test_rules_corruptions.py"],
    "corruptions/robobev.py": ["tests/corruptions/test_rules_robobev.py", "tests/corruptions/test_nuscenes_c.py"],
    "corruptions/nuscenes_c.py": ["tests/corruptions/test_rules_robobev.py", "tests/corruptions/test_nuscenes_c.py"],
    "corruptions/delivery.py": ["tests/corruptions/test_rules_delivery.py"],
    "corruptions/faults.py": ["tests/corruptions/test_rules_faults.py", "tests/corruptions/test_rules_alignment.py", "tests/corruptions/test_rules_delivery.py",
                              "tests/corruptions/test_rules_corruptions.py"],
    "rctad/model/rca/score.py": ["tests/model/test_rules_rca.py"],
    "rctad/model/rca/cues.py": ["tests/model/test_rules_cues.py"],
    "rctad/model/rca/filo.py": ["tests/model/test_rules_rca.py"],
    "rctad/model/rca/fusion.py": ["tests/model/test_rules_rca.py"],
    "rctad/model/rca/bank.py": ["tests/model/test_rules_rca.py", "tests/model/test_rca.py"],
    "rctad/model/rca/warp.py": ["tests/model/test_rules_rca.py", "tests/model/test_rca.py"],
    "rctad/model/rca/module.py": ["tests/model/test_rules_rca.py", "tests/model/test_rca.py", "tests/model/test_rca_switches.py"],
    "rctad/runtime/checkpoint.py": ["tests/train/test_rules_checkpoint.py"],
}

SKIP_OPERATOR, SKIP_SAMPLE = "operator outside the focused set", "not in the sample"

# cosmic-ray operator names kept by default (the focused set, module doc)
FOCUSED = {"core/NumberReplacer", "core/AddNot", "core/ReplaceTrueWithFalse", "core/ReplaceFalseWithTrue",
           "core/ReplaceAndWithOr", "core/ReplaceOrWithAnd", "core/ReplaceBreakWithContinue",
           "core/ReplaceContinueWithBreak", "core/ExceptionReplacer", "core/ZeroIterationForLoop",
           "core/ReplaceUnaryOperator_USub_UAdd", "core/ReplaceUnaryOperator_Delete_Not",
           "core/ReplaceUnaryOperator_Delete_USub"}
FOCUSED |= {f"core/ReplaceBinaryOperator_{a}_{b}" for a, b in
            [("Add", "Sub"), ("Sub", "Add"), ("Mult", "Div"), ("Div", "Mult"), ("FloorDiv", "Div"),
             ("Pow", "Mult"), ("Mod", "FloorDiv")]}
FOCUSED |= {f"core/ReplaceComparisonOperator_{a}_{b}" for a, b in
            [("Lt", "LtE"), ("Lt", "GtE"), ("LtE", "Lt"), ("LtE", "Gt"), ("Gt", "GtE"), ("Gt", "LtE"),
             ("GtE", "Gt"), ("GtE", "Lt"), ("Eq", "NotEq"), ("NotEq", "Eq"), ("Is", "IsNot"),
             ("IsNot", "Is"), ("In", "NotIn"), ("NotIn", "In")]}


def bin_of(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def scratch_copy(dest: Path) -> None:
    """The tracked tree (plus the data link) under `dest`, mapped packages linked into rctad/; over an
    existing copy it refreshes every file (the modules under test are unmutated between runs)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split("\n")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file() and not src.is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    for rel in ("data/nuscenes-synth",):
        if (ROOT / rel).exists() and not (dest / rel).is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            os.symlink((ROOT / rel).resolve(), dest / rel)
    for pkg in ("corruptions", "cli", "reports"):
        if not (dest / "rctad" / pkg).is_symlink():
            os.symlink(f"../{pkg}", dest / "rctad" / pkg)


def pytest_options(conftest: bool) -> str:
    """Serial, quiet, stop at the first failure, the project's addopts cleared; xdist (if installed) off."""
    import importlib.util
    opts = "-x -q -p no:cacheprovider -o addopts="
    opts += "" if conftest else " --noconftest"
    return opts + (" -p no:xdist" if importlib.util.find_spec("xdist") else "")


def write_config(path: Path, module: str, tests: list[str], timeout: float, conftest: bool = False) -> None:
    cmd = f"{sys.executable} -m pytest {pytest_options(conftest)} " + " ".join(tests)
    lines = ["[cosmic-ray]", f'module-path = "{module}"', f"timeout = {timeout}", "excluded-modules = []",
             f'test-command = "{cmd}"', "", "[cosmic-ray.distributor]", 'name = "local"', ""]
    path.write_text("\n".join(lines))


def select(db_path: Path, all_ops: bool, sample: int | None, seed: int) -> None:
    """Mark as skipped the mutants outside the focused operator set and, with `sample`, all but a
    seeded uniform sample of `sample` of the rest (one bulk write; cr-filter-operators writes one by one)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(db_path), WorkDB.Mode.open) as db:
        items = sorted(db.pending_work_items, key=lambda i: i.job_id)
        keep = [i.job_id for i in items if all_ops or all(m.operator_name in FOCUSED for m in i.mutations)]
        off_set = sorted({i.job_id for i in items} - set(keep))
        db.set_multiple_results(off_set, WorkResult(output=SKIP_OPERATOR, worker_outcome=WorkerOutcome.SKIPPED))
        if sample is not None and sample < len(keep):
            import random
            chosen = set(random.Random(seed).sample(keep, sample))
            db.set_multiple_results([j for j in keep if j not in chosen],
                                    WorkResult(output=SKIP_SAMPLE, worker_outcome=WorkerOutcome.SKIPPED))


def report(db_path: Path, module: str) -> tuple[int, int]:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    killed = total = unsampled = timeouts = 0
    survivors, errors = [], []
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        pending = len(db.pending_work_items)
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                unsampled += result.output == SKIP_SAMPLE
                continue
            if result.worker_outcome != WorkerOutcome.NORMAL or result.test_outcome == TestOutcome.INCOMPETENT:
                errors.append(f"{item.mutations[0].operator_name} line {item.mutations[0].start_pos[0]}: "
                              f"{result.worker_outcome}")  # the mutant could not be tested: not scored
                continue
            total += 1
            if result.test_outcome == TestOutcome.SURVIVED:
                survivors.append((item, result))
            else:  # the tests failed, or timed out (cosmic-ray's rule: a kill)
                killed += 1
                timeouts += result.output == "timeout"
    print(f"\n=== {module}: {killed} / {total} killed ({100.0 * killed / max(total, 1):.1f} %), "
          f"{len(survivors)} survived" + (f"; a seeded sample, {unsampled} more not run" if unsampled else "")
          + (f"; {pending} of the selection not run (time budget)" if pending else "")
          + (f"; {timeouts} of the kills by timeout" if timeouts else "")
          + (f"; {len(errors)} not testable (not scored): {'; '.join(errors)}" if errors else ""))
    for item, result in survivors:
        m = item.mutations[0]
        print(f"--- survivor {m.operator_name} #{m.occurrence} line {m.start_pos[0]}")
        print("\n".join(ln for ln in (result.diff or "").splitlines() if ln[:1] in "+-" and ln[:3] not in ("+++", "---")))
    return killed, total


def cosmic_ray(*args, work: Path, env: dict, module: str, budget_s: float | None = None) -> None:
    proc = subprocess.Popen([bin_of("cosmic-ray"), *map(str, args)], cwd=work, env=env, start_new_session=True)
    try:
        proc.wait(timeout=budget_s)
    except subprocess.TimeoutExpired:  # the time budget: stop, and put the unmutated module back
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()
        shutil.copy2(ROOT / module, work / module)
        print(f"time budget of {budget_s:.0f} s reached for {module}: the mutants run so far are scored")
        return
    if proc.returncode != 0:
        sys.exit(f"cosmic-ray {args[0]} failed for {module} (exit {proc.returncode}); "
                 "the baseline must pass: run the test files on the unmutated tree first")


def in_process(db_path: Path, module: str, tests: list[str], timeout: float) -> None:
    """Run the pending mutants of a session in this process: each mutated source is executed as the module
    (its package attribute, sys.modules entry and every global bound to the module or to one of its
    functions / classes swapped, see `bind`), then pytest.main runs the test files. The imports (torch,
    ...) are paid once, not once per mutant: on a loaded machine that is minutes per mutant. Only for modules whose test files import the
    module, or names from it, and whose functions no other module stores in a table at import (the corruption
    registry does: corruptions/ runs through cosmic-ray)."""
    import importlib
    import types

    import pytest
    from cosmic_ray.mutating import mutate_code
    from cosmic_ray.plugins import get_operator
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult

    sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
    name = module.removesuffix(".py").replace("/", ".")
    name = name if name.startswith("rctad.") else f"rctad.{name}"
    original = importlib.import_module(name)
    source = (ROOT / module).read_text()
    parent, short = name.rsplit(".", 1)
    test_mods = [importlib.import_module(Path(t).stem) for t in tests]

    def bind(old, new):
        """Every reference to the module, or to a function / class of it, in the test modules and the loaded
        rctad modules (`from .checkpoint import load_checkpoint` elsewhere) now points at `new`'s."""
        sys.modules[name] = new
        setattr(importlib.import_module(parent), short, new)
        names = {id(v): k for k, v in vars(old).items()
                 if isinstance(v, (types.FunctionType, type)) and getattr(v, "__module__", None) == name}
        holders = test_mods + [m for k, m in list(sys.modules.items()) if k.startswith("rctad.") and k != name and m]
        for holder in holders:
            for key, value in list(vars(holder).items()):
                if value is old:
                    setattr(holder, key, new)
                elif id(value) in names and hasattr(new, names[id(value)]):
                    setattr(holder, key, getattr(new, names[id(value)]))

    def alarm(signum, frame):
        raise TimeoutError("mutant timed out")

    signal.signal(signal.SIGALRM, alarm)
    opts = ["-x", "-q", "-p", "no:cacheprovider", "--noconftest", "-o", "addopts=", "-p", "no:randomly"]
    if pytest.main([*opts, *tests]) != 0:
        sys.exit(f"the tests fail on the unmutated {module}: fix them first")
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        for item in list(db.pending_work_items):
            m = item.mutations[0]
            code = mutate_code(source, get_operator(m.operator_name)(**(m.operator_args or {})), m.occurrence)
            if code is None:
                db.set_result(item.job_id, WorkResult(output="no mutation", worker_outcome=WorkerOutcome.NO_TEST))
                continue
            mod = types.ModuleType(name)
            mod.__file__, mod.__package__ = str(ROOT / module), parent
            sys.modules[name] = mod
            try:
                exec(compile(code, str(ROOT / module), "exec"), mod.__dict__)
            except Exception as err:  # the mutant does not even import: a kill
                bind(mod, original)
                db.set_result(item.job_id, WorkResult(output=repr(err), test_outcome=TestOutcome.KILLED,
                                                      worker_outcome=WorkerOutcome.NORMAL, diff=""))
                continue
            bind(original, mod)
            signal.alarm(int(timeout))
            try:
                rc = pytest.main([*opts, *tests])
            except TimeoutError:
                rc = 1
            finally:
                signal.alarm(0)
                bind(mod, original)
            import difflib
            diff = "\n".join(difflib.unified_diff(source.splitlines(), code.splitlines(), lineterm="", n=0))
            outcome = TestOutcome.SURVIVED if rc == 0 else TestOutcome.KILLED
            db.set_result(item.job_id, WorkResult(output=f"in process, pytest exit {int(rc)}", test_outcome=outcome,
                                                  worker_outcome=WorkerOutcome.NORMAL, diff=diff))


def run_module(module: str, tests: list[str], args: argparse.Namespace, work: Path) -> tuple[int, int]:
    env = dict(os.environ, PYTHONPATH=str(work), OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    name = module.replace("/", "_").removesuffix(".py")
    cfg, db = work / f"{name}.toml", work / f"{name}.sqlite"
    write_config(cfg, module, tests, args.timeout, args.conftest)
    if args.recheck and db.exists():  # survivors run again against the tree (tests, docs) as it is now
        if not args.in_process:  # (in process: the checkout's tests, baseline run by in_process)
            scratch_copy(work)
            cosmic_ray("baseline", cfg, work=work, env=env, module=module)
        with sqlite3.connect(db) as con:
            con.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED' AND worker_outcome = 'NORMAL'")
    if not db.exists():  # a kept session resumes where it stopped
        cosmic_ray("init", cfg, db, work=work, env=env, module=module)
        select(db, args.all_operators, args.sample, args.seed)
        if not args.in_process:
            cosmic_ray("baseline", cfg, work=work, env=env, module=module)
    if args.in_process:
        in_process(db, module, tests, args.timeout)
        return report(db, module)
    cosmic_ray("exec", cfg, db, work=work, env=env, module=module,
               budget_s=None if args.minutes is None else 60.0 * args.minutes)
    return report(db, module)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("modules", nargs="*", help="paths relative to the repository root (see --list)")
    ap.add_argument("--tests", nargs="+", help="test files to run instead of the module's defaults")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per mutant (a timeout is a kill)")
    ap.add_argument("--keep", type=Path, help="work folder to keep (sessions, configs); default: temporary")
    ap.add_argument("--all-operators", action="store_true", help="cosmic-ray's full operator set")
    ap.add_argument("--sample", type=int, help="run a seeded uniform sample of this many mutants per module")
    ap.add_argument("--seed", type=int, default=0, help="seed of --sample")
    ap.add_argument("--minutes", type=float, help="time budget per module for the mutant runs; the mutants run "
                    "in random order, so those done by then are a uniform subsample")
    ap.add_argument("--recheck", action="store_true", help="with --keep: run the survivors of the kept session "
                    "again against the test files as they are now (after new tests were written)")
    ap.add_argument("--conftest", action="store_true", help="load tests/conftest.py (for integration test files "
                    "given with --tests; the rule tests need none)")
    ap.add_argument("--in-process", action="store_true", help="run the mutants in this process on the checkout's "
                    "tests (see in_process; the module file itself is never written)")
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args()
    if args.list or not args.modules:
        for m, t in MODULES.items():
            print(f"{m}: {' '.join(t)}")
        return
    unknown = [m for m in args.modules if not (ROOT / m).is_file()]
    if unknown:
        sys.exit(f"no such module: {', '.join(unknown)} (paths relative to {ROOT}; see --list)")
    work = args.keep or Path(tempfile.mkdtemp(prefix="rctad-mutation-"))
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "rctad").exists():
        scratch_copy(work)
    scores = {m: run_module(m, args.tests or MODULES.get(m, RULES), args, work)
              for m in args.modules}
    print("\n=== scores")
    for m, (k, t) in scores.items():
        print(f"{m}: {k} / {t} ({100.0 * k / max(t, 1):.1f} %)")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
