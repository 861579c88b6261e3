"""Property-based fuzzing of every parser a user's text reaches, and of the command line: whatever
is typed, the answer is a result or one StableTrackerError line, never a traceback (issue #23).

Budget: the hypothesis profile of tests/conftest.py ("fast" for `make test`, "thorough" for
`make test-all`). The command lines are drawn so that each fails fast (no training, no evaluation
starts): a part that is always wrong is added, the drawn parts are checked before it or beside it."""

from __future__ import annotations

import json
import string
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stabletracker.errors import StableTrackerError, one_line

pytestmark = pytest.mark.filterwarnings("ignore")  # numpy's overflow warnings on drawn extremes


@pytest.fixture(autouse=True)
def _process_flags_untouched(monkeypatch):
    """fly/train in process would set the thread count and flush subnormals for the whole test
    process (runtime.configure_process); what these tests check comes before either matters."""
    monkeypatch.setattr("stabletracker.runtime.configure_process", lambda *a, **k: None)

SPECIAL = ["nan", "inf", "-inf", ".nan", ".inf", "-1", "0", "1e309", "1e-320", "", " ", "[1,2]", "{a: 1}",
           "!!python/object/apply:os.system ['true']", "\x00", "é", "1_000", "0x10", "true", "null", "- -",
           "9" * 30, "-" * 3, ",", "=", "'", '"']  # fmt: skip
TEXT = st.one_of(st.sampled_from(SPECIAL), st.text(string.printable, max_size=12),
                 st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str))  # fmt: skip
SHAC_KEYS = ["horizon", "actor_lr", "critic_lr", "betas", "gamma", "td_lambda", "init_std", "final_std",
             "checkpoint_every_steps", "test_every_steps", "critic_minibatches", "weight_decay", "target_polyak",
             "task.num_scenes", "task.reward.alive", "task.reward.perception", "task.sim.command_delay_steps",
             "task.perception.sensor.latency_steps", "task.paths.speed_max_mps", "task", "nope.key", "",
             "task.randomisation.sensor_latency_steps", "task.randomisation.dropout_prob",
             "task.randomisation.harsh_fraction", "task.randomisation.command_delay_steps"]  # fmt: skip
KEYS = st.one_of(st.sampled_from(SHAC_KEYS), st.text(string.ascii_letters + "._", max_size=10))
ITEMS = st.lists(st.one_of(st.builds(lambda k, v: f"{k}={v}", KEYS, TEXT), TEXT), max_size=4)


def _refused_or_built(build, *args, **kwargs):
    """Call ``build``: it returns, or raises a StableTrackerError that is one line once the CLI
    escapes what the user typed (errors.one_line); anything else fails."""
    try:
        return build(*args, **kwargs)
    except StableTrackerError as exc:
        assert len(one_line(str(exc)).splitlines()) == 1, str(exc)
        typed = repr(args)  # a line break the message holds must be one the user typed
        assert "\n" not in str(exc) or "\\n" in typed or "\\r" in typed or "\\x" in typed, str(exc)
        return None


@given(ITEMS)
def test_key_value_overrides_of_a_shac_config(items):
    from stabletracker.algorithms.shac.config import preset
    from stabletracker.config import apply_overrides, replace_nested

    _refused_or_built(lambda typed: replace_nested(preset("tiny"), apply_overrides({}, typed)), items)


@given(ITEMS)
def test_perturbation_items(items):
    from stabletracker.evaluation.perturb import Perturbation

    _refused_or_built(Perturbation.from_items, items)


@given(st.builds(lambda kind, items: ",".join([kind, *items]), st.sampled_from(["ideal", "realistic", "x", ""]),
                 ITEMS))  # fmt: skip
def test_sensor_specs(spec):
    from stabletracker.task.perception import PerceptionConfig

    _refused_or_built(PerceptionConfig.from_spec, spec)


@given(st.builds(lambda name, items: ",".join([name, *items]), st.sampled_from(["ours", "rotorpy", "x"]),
                 st.lists(st.sampled_from(["aero=on", "aero=off", "rates=ours", "rates=rotorpy", "aero=1", "x"])
                          | TEXT, max_size=3)))  # fmt: skip
def test_sim_specs(spec):
    from stabletracker.dynamics.rotorpy_sim import parse_sim

    _refused_or_built(parse_sim, spec)


@given(st.one_of(TEXT, st.lists(st.one_of(st.integers(-5, 2**64).map(str),
                                          st.tuples(st.integers(-5, 2**64), st.integers(-5, 2**64))
                                          .map(lambda r: f"{r[0]}-{r[1]}")), max_size=4).map(",".join)))  # fmt: skip
def test_seed_lists(text):
    from stabletracker.sweep import parse_seeds

    seeds = _refused_or_built(parse_seeds, text)
    if seeds is not None:
        assert seeds == sorted(set(seeds)) and len(seeds) <= 1000 and all(0 <= s < 2**63 for s in seeds)


UDP = st.builds(lambda h, p: f"udp:{h}:{p}", st.sampled_from(["127.0.0.1", "host", ""]), st.integers(-1, 10**6))


@given(st.one_of(TEXT, UDP, st.integers(-1, 999).map(lambda n: f"mavlink:{n}")))
def test_target_sources(spec):
    from stabletracker.deploy.mavlink import parse_target

    got = _refused_or_built(parse_target, spec)
    if got and got[0] == "udp":
        assert 1 <= got[1][1] <= 65535


ROW = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), TEXT), min_size=0, max_size=5)


@given(st.one_of(st.binary(max_size=300),
                 st.lists(ROW, max_size=8).map(lambda rows: "\n".join(["t,x,y,z", *map(",".join, rows)]).encode()),
                 st.lists(st.tuples(st.floats(-1e5, 1e5), st.floats(-2e4, 2e4)), min_size=4, max_size=8)
                 .map(lambda r: ("t,x,y,z\n" + "".join(f"{t},{x},0,0\n" for t, x in sorted(r))).encode())))  # fmt: skip
def test_target_csv_files(tmp_path_factory, data):
    from stabletracker.targets import load_csv_path

    path = tmp_path_factory.mktemp("csv") / "path.csv"
    path.write_bytes(data)
    _refused_or_built(load_csv_path, path, dt_s=0.5)


@given(st.lists(st.one_of(TEXT, st.just('{"t": 1, "phase": "fly"}'), st.just('{"event": "x"}'),
                          st.just('{"t": "a", "latency_ms": null}'), st.just("[1, 2]")), max_size=5))  # fmt: skip
def test_flight_logs(tmp_path_factory, lines):
    from stabletracker.deploy.log import summarize_log

    path = tmp_path_factory.mktemp("log") / "flight.jsonl"
    path.write_text("\n".join(lines))
    _refused_or_built(summarize_log, path)


@given(TEXT)
def test_fly_origins(text):
    from stabletracker.cli.fly import _origin

    _refused_or_built(_origin, text)


# ---------------------------------------------------------------- the command line, in process

NO_POLICY = ["no/such/policy.pt", "follower", "planner:x=1", "", "-", "planner:" + "a=1," * 3]
FLAGS = {  # command: (flags with drawn values, the always-failing part that ends every draw fast)
    "eval": (["--speed", "--distance", "--duration", "--seed", "--perturb", "--sensor", "--sim", "--trajectory",
              "--perspective", "--suite", "--max-runs"], ["--policy", "no/such/policy.pt"]),
    "train": (["--seed", "--preset", "--threads", "--device"], ["total_steps=0"]),  # no --algo: SB3 checks later
    "export": (["--checkpoint"], ["--checkpoint", "no/such/policy.pt"]),
    "ship": (["--duration", "--policy", "--why"], ["no/such/run"]),
    "sweep": (["--seeds", "--grid", "--jobs", "--duration", "--preset"], ["total_steps=0"]),
    "fly": (["--origin", "--connect", "--target", "--distance-m", "--stale-odometry-ms", "--wait-s", "--duration-s",
             "--hover-throttle", "--prestream-s"], ["--policy", "no/such/policy.pt"]),
}  # fmt: skip
VALUES = st.one_of(TEXT, st.sampled_from(NO_POLICY), st.sampled_from(["1", "2", "0.5", "tiny", "shac", "cpu"]))


@st.composite
def command_lines(draw):
    command = draw(st.sampled_from(sorted(FLAGS)))
    flags, failing = FLAGS[command]
    argv = [command]
    for flag in draw(st.lists(st.sampled_from(flags), max_size=4)):
        argv += [flag, draw(VALUES)]
    if command in ("train", "sweep"):  # positional overrides, the failing one last
        argv += draw(st.lists(st.builds(lambda k, v: f"{k}={v}", st.sampled_from(SHAC_KEYS[:-3]), TEXT), max_size=2))
    return argv, failing, draw(st.booleans())


@given(command_lines())
def test_the_command_line_never_shows_a_traceback(tmp_path_factory, cli, drawn):
    argv, failing, as_json = drawn
    out_dir = tmp_path_factory.mktemp("out")
    outputs = {"export": ["--onnx", str(out_dir / "p.onnx")], "train": ["--out", str(out_dir / "run")],
               "sweep": ["--out", str(out_dir / "sweep")], "ship": ["--out", str(out_dir / "ship")]}  # fmt: skip
    argv = argv + outputs.get(argv[0], []) + failing + (["--json"] if as_json and argv[0] == "eval" else [])
    code, out, err = cli(argv)
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in out + err and len(err.strip().splitlines()) <= 2, (argv, err)
    if code == 0 and "--json" in argv:
        json.loads(out)
    assert not Path("no/such").exists()
