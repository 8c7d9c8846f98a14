"""The evaluation and the demo through a real `codriver-server` process over zenoh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from phone_side.car.settings import DriveSettings
from phone_side.cli import main
from phone_side.lab.evaluation.demo import GIF_MAX_BYTES, write_gif
from phone_side.lab.evaluation.server_process import ServerProcess, free_local_endpoint
from phone_side.lab.evaluation.settings import TrialSettings
from phone_side.lab.evaluation.trial import Driver
from shared import SessionConfig, open_session


def test_advice_is_never_applied_before_capture_plus_latency(random_policy: Path) -> None:
    endpoint = free_local_endpoint()
    latency_s = 0.4
    settings = TrialSettings(
        scenario="zigzag", advisor="server", latency_s=latency_s,
        driving=DriveSettings(max_age_s=2.0, policy=str(random_policy)),
    )  # fmt: skip
    car = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    with (
        ServerProcess(["--backend", "oracle", "--listen", endpoint, "--http", "off"]),
        open_session(car) as session,
        Driver(settings, vehicle="latency-check", session=session) as driver,
    ):
        results = [driver.run(seed) for seed in (0, 1)]
        assert driver.gate is not None and driver.gate.lost == 0
    for result in results:
        assert result.advised_ticks > 0, result
        # Age = car clock now - capture time of the frame answered: never below the latency.
        assert min(result.instruction_ages_s) >= latency_s
        assert max(result.instruction_ages_s) <= 2.0
        # Until the first answer is due the car drives on its own head.
        assert result.advised_ticks <= result.ticks - round(latency_s * 30)


def test_a_paced_trial_puts_the_cars_real_load_on_a_slow_server(random_policy: Path) -> None:
    """Paced, the simulation keeps to the wall clock and a server whose answers take 0.3 s, one
    at a time per vehicle, answers fewer frames than the car sends (it keeps only the newest),
    each at least 0.3 s old when used."""
    endpoint = free_local_endpoint()
    settings = TrialSettings(
        scenario="S010", advisor="server", latency_source="paced",
        driving=DriveSettings(max_age_s=2.0, policy=str(random_policy)),
    )  # fmt: skip
    car = SessionConfig(mode="peer", listen=("tcp/127.0.0.1:0",), connect=(endpoint,))
    server = ["--backend", "oracle", "--listen", endpoint, "--http", "off",
              "--answer-delay", "0.3", "--max-inflight", "1"]  # fmt: skip
    with (
        ServerProcess(server),
        open_session(car) as session,
        Driver(settings, vehicle="paced-check", session=session) as driver,
    ):
        result = driver.run(0)
    assert result.wall_s is not None and result.wall_s >= 0.95 * result.time_s
    assert result.frames_sent is not None and result.frames_answered is not None
    assert 0 < result.frames_answered < result.frames_sent
    assert result.instruction_ages_s and min(result.instruction_ages_s) >= 0.3


def test_eval_cli_runs_seeded_trials_in_parallel_and_writes_json(
    random_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "eval.json"
    policy = str(random_policy)
    argv = ["eval", "--scenario", "S010", "--trials", "4", "--advisor", "none", "--seed", "7",
            "--policy", policy, "--workers", "2", "--json", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(out.read_text())
    (batch,) = report["batches"]
    assert batch["trials"] == 4 and batch["settings"]["scenario"] == "S010"
    assert sum(batch["outcomes"].values()) == 4
    assert 0.0 <= batch["ci95"][0] <= batch["success_rate"] <= batch["ci95"][1] <= 1.0
    assert "S010 none" in capsys.readouterr().out
    again = tmp_path / "again.json"
    assert main([*argv[:-3], "--workers", "1", "--json", str(again), "--no-progress"]) == 0
    assert json.loads(again.read_text())["batches"][0]["outcomes"] == batch["outcomes"]


def test_eval_cli_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "--scenario", "no-such-scene", "--advisor", "none", "--trials", "1",
                 "--workers", "1", "--no-progress"]) == 2  # fmt: skip
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("codriver-car eval: error:")


def test_demo_drives_with_the_advisor_and_writes_its_pictures(
    random_policy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", "--policy", str(random_policy), "--out", str(tmp_path),
                 "--max-seconds", "3"])  # fmt: skip
    out = capsys.readouterr().out
    assert code in (0, 1)  # an untrained policy may not reach the goal
    assert "dashboard: http://127.0.0.1:" in out
    advised = next(line for line in out.splitlines() if line.startswith("advised"))
    assert not advised.startswith("advised 0%")
    assert (tmp_path / "zigzag-camera.gif").stat().st_size > 10_000
    assert (tmp_path / "zigzag-path.png").stat().st_size > 10_000
    assert any(" of 12.5 m " in line for line in out.splitlines())  # the progress line
    assert "pybullet build time" not in out


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--scenario", "no-such-scene"], "no-such-scene"),
        (["--policy", "/no/such/policy.pt"], "/no/such/policy.pt"),
    ],
)
def test_demo_errors_are_one_line_before_any_advisor_starts(
    argv: list[str], names: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["demo", *argv]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert (
        len(lines) == 1 and lines[0].startswith("codriver-car demo: error:") and names in lines[0]
    )


@pytest.mark.parametrize("workers", ["1", "2"])
def test_eval_names_a_missing_policy_in_one_line(
    workers: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "--scenario", "zigzag", "--advisor", "server", "--backend", "oracle",
            "--trials", "2", "--workers", workers, "--policy", "/no/such/policy.pt"]  # fmt: skip
    assert main(argv) == 2
    captured = capsys.readouterr()
    (line,) = captured.out.strip().splitlines()
    assert line == "codriver-car eval: error: policy checkpoint not found: /no/such/policy.pt"
    assert "Traceback" not in captured.err


def test_the_demo_gif_fits_in_a_megabyte(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (160, 320, 3), dtype=np.uint8) for _ in range(220)]
    size = write_gif(tmp_path / "noise.gif", frames, 100.0)
    assert size <= GIF_MAX_BYTES


def test_the_fixed_advisor_drives_one_row_of_the_policy(random_policy: Path) -> None:
    settings = TrialSettings(
        scenario="S010", advisor="fixed", fixed_command="LEFT",
        driving=DriveSettings(policy=str(random_policy)),
    )  # fmt: skip
    with Driver(settings, vehicle="fixed") as driver:
        result = driver.run(0)
    assert result.advised_ticks >= result.ticks - 2  # answered from the second tick on
    assert result.frames_sent is not None and 1 <= result.frames_sent <= result.ticks
    # A frame every 0.1 s, answered at once; a frame is one tick old when it is sent.
    assert max(result.instruction_ages_s) <= 0.1 + 1 / 30 + 1e-6


def test_a_speed_cap_limits_every_applied_throttle(random_policy: Path) -> None:
    def throttles(cap: float) -> list[float]:
        driving = DriveSettings(max_throttle=cap, policy=str(random_policy))
        settings = TrialSettings(scenario="S010", driving=driving)
        applied: list[float] = []
        with Driver(settings, vehicle="capped") as driver:
            driver.run(0, on_tick=lambda report: applied.append(report.decision.throttle))
        return applied

    assert max(throttles(1.0)) > 0.25  # the policy asks for more than the cap
    assert 0 < max(throttles(0.25)) <= 0.25


def test_eval_runs_against_an_openai_compatible_vlm(
    random_policy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--backend openai` with the model's flags: the codriver-server eval starts asks the
    model server (a stand-in that checks every request as vLLM would) about each frame."""
    from tests.advisor_server.test_openai_backend import MODEL, FakeVLLM

    monkeypatch.setenv("TEST_VLLM_KEY", "sk-test-key")
    vllm = FakeVLLM()
    out = tmp_path / "eval.json"
    argv = ["eval", "--scenario", "S010", "--trials", "1", "--workers", "1", "--no-progress",
            "--policy", str(random_policy), "--backend", "openai", "--base-url", vllm.base_url,
            "--model", MODEL, "--api-key-env", "TEST_VLLM_KEY", "--json", str(out)]  # fmt: skip
    try:
        assert main(argv) == 0
    finally:
        vllm.close()
    (batch,) = json.loads(out.read_text())["batches"]
    assert batch["backend"] == "openai" and batch["advised_share"] > 0
    assert vllm.requests and not vllm.problems  # real requests, each with its image
