"""`--device`: cuda is refused with its reason where torch finds no GPU, before any work; an explicit
cpu is the default bit for bit; models moved to a device keep their weights; on a GPU, the planner
plans there and acts as on the CPU."""

import json
import re
import subprocess
import sys
import traceback
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.overrides import TorchFunctionMode

import envs
from helpers import tiny_reproduction
from safediff.cli import main
from safediff.planning import PlannerConfig, make_planner
from safediff.training.distributed import Processes

ROOT = Path(__file__).resolve().parents[1]
NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="torch finds a CUDA GPU here")
GPU = pytest.mark.skipif(not torch.cuda.is_available(), reason="torch finds no CUDA GPU here")
REFUSED = (
    r"--device cuda: torch finds no CUDA GPU here \(torch .*torch.cuda.is_available\(\) is False\); install a CUDA"
)
DEVICES = ["cpu", pytest.param("cuda", marks=GPU)]


def _evaluate(folder: Path, out: Path, *options: str) -> int:
    return main(
        [
            "evaluate",
            "--robot",
            "point_mass",
            "--episodes",
            "2",
            "--max-steps",
            "4",
            "--batch",
            "2",
            "--warm-start",
            "2",
            "--models",
            str(folder),
            "--json",
            str(out),
            *options,
        ]
    )


@NO_GPU
def test_evaluate_and_train_refuse_cuda_before_any_work(smoke_models, tmp_path, capsys):
    folder = smoke_models["states"].diffusion_path.parent
    assert _evaluate(folder, tmp_path / "result.json", "--device", "cuda") == 2
    assert not (tmp_path / "result.json").exists()
    assert re.fullmatch(f"safediff evaluate: error: {REFUSED}.*\n", capsys.readouterr().err)
    out = tmp_path / "trained"
    train = ["train", "value", "--robot", "point_mass", "--data", str(tmp_path / "none.npz"), "--out", str(out)]
    assert main(train) == 2 and "none.npz" in capsys.readouterr().err  # on the CPU: the missing dataset
    assert main([*train, "--device", "cuda"]) == 2 and not out.exists()
    assert re.fullmatch(f"safediff train: error: {REFUSED}.*\n", capsys.readouterr().err)  # refused first


@NO_GPU
def test_the_demo_refuses_cuda_before_any_work(smoke_models, tmp_path, capsys):
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    out = tmp_path / "demo"
    demo = ["demo", "--robots", "point_mass", "--checkpoints", str(checkpoints), "--out", str(out), "--episodes", "1"]
    assert main([*demo, "--search", "1", "--device", "cuda"]) == 2 and not out.exists()
    assert re.fullmatch(f"safediff demo: error: {REFUSED}.*\n", capsys.readouterr().err)


@NO_GPU
def test_reproduce_refuses_cuda_before_any_work(smoke_models, tmp_path, capsys):
    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    out = tmp_path / "reproduce"
    reproduce = ["reproduce", "--quick", "--robots", "point_mass", "--checkpoints", str(checkpoints), "--out", str(out)]
    for options in (("--device", "cuda"), ("--device", "cuda", "--check")):
        assert main([*reproduce, *options]) == 2 and not out.exists()
        assert re.fullmatch(f"safediff reproduce: error: {REFUSED}.*\n", capsys.readouterr().err)


@NO_GPU
def test_the_models_the_trainer_and_the_latency_benchmark_refuse_cuda(smoke_models, tmp_path):
    with pytest.raises(ValueError, match=REFUSED):
        smoke_models["states"].to("cuda")
    with pytest.raises(ValueError, match=REFUSED):
        Processes().start("cuda")
    run = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "planning_latency.py"), "--device", "cuda"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and run.stdout == ""
    assert re.search(REFUSED, run.stderr)


def test_an_unknown_device_says_which_there_are(smoke_models):
    with pytest.raises(ValueError, match=r"unknown device 'tpu'; valid devices: \['cpu', 'cuda'\]"):
        smoke_models["states"].to("tpu")


def test_an_explicit_cpu_evaluation_is_the_default_bit_for_bit(smoke_models, tmp_path):
    folder = smoke_models["states"].diffusion_path.parent
    summaries = []
    for name, options in (("default", ()), ("cpu", ("--device", "cpu"))):
        assert _evaluate(folder, tmp_path / f"{name}.json", *options, "--method", "feasible") == 0
        summary = json.loads((tmp_path / f"{name}.json").read_text())
        summary.pop("latency_ms")  # wall time
        summaries.append(summary)
    assert "device" not in summaries[0]  # a CPU summary has the keys it had before there was a choice
    assert summaries[0] == summaries[1]


@pytest.mark.parametrize("device", DEVICES)
def test_models_moved_to_a_device_keep_their_weights(smoke_models, device):
    models = smoke_models["states"]
    moved = models.to(device)
    assert moved.device == torch.device(device) and models.device == torch.device("cpu")
    assert moved.fingerprint == models.fingerprint
    for name in ("diffusion", "value", "inverse_dynamics", "dynamics"):
        network = getattr(moved, name).network(moved.device)
        weights = network.state_dict()
        assert all(tensor.device.type == device for tensor in weights.values())
        original = getattr(models, name).network().state_dict()
        assert weights.keys() == original.keys()
        for key, tensor in weights.items():
            assert torch.equal(tensor.cpu(), original[key]), f"{name}.{key}"


FACTORIES = {torch.zeros, torch.ones, torch.empty, torch.full, torch.arange, torch.tensor, torch.as_tensor}
FACTORIES |= {torch.asarray, torch.randn, torch.rand, torch.randint, torch.linspace, torch.eye, torch.from_numpy}
PLANNING = str(ROOT / "safediff" / "planning")


class DevicelessTensors(TorchFunctionMode):
    """Records the planning package's calls of torch's factories that name no device: on a GPU they
    would make CPU tensors. A tensor made from a tensor keeps its device, and a draw from a (CPU)
    generator is moved by design (`EpisodeNoise`)."""

    def __init__(self) -> None:
        super().__init__()
        self.found: set[str] = set()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        inherited = bool(args) and isinstance(args[0], torch.Tensor)
        if func in FACTORIES and "device" not in kwargs and "generator" not in kwargs and not inherited:
            ours = [f for f in traceback.extract_stack()[:-1] if f.filename.startswith(str(ROOT / "safediff"))]
            if ours and ours[-1].filename.startswith(PLANNING):
                self.found.add(f"{Path(ours[-1].filename).name}:{ours[-1].lineno} {ours[-1].line}")
        return func(*args, **kwargs)


@pytest.mark.parametrize("trajectory", ["states", "states-actions"])
def test_the_planners_make_every_tensor_on_the_models_device(smoke_models, trajectory):
    """What a GPU run needs, checked on any machine: no tensor of a control step is made on the CPU by default."""
    methods = ["diffuser", "projection", "feasible", "cbf"] + (["mppi"] if trajectory == "states" else [])
    with DevicelessTensors() as audit:
        for method in methods:
            environments = [envs.load("point_mass", "dynamic", task_kwargs={"random": seed}) for seed in (0, 1)]
            observations = [env.reset().observation for env in environments]
            planner = make_planner(smoke_models[trajectory], PlannerConfig(method=method, batch=4), [0, 1])
            for _ in range(2):
                actions = planner.act(observations)
                observations = [env.step(a).observation for env, a in zip(environments, actions)]
    assert not audit.found, "\n".join(sorted(audit.found))


@GPU
@pytest.mark.parametrize("method", ["diffuser", "projection", "feasible", "cbf", "mppi"])
def test_planning_on_a_gpu_keeps_the_guarantees_and_the_cpus_noise(smoke_models, method):
    """A seed draws the same noise on both devices, so the unprojected plans (diffuser's) agree to the
    kernels' rounding; a safety stage's thresholds and the selection may turn on that rounding, so
    there the guarantees are checked: plans start at the current state, actions inside the action set."""
    config = PlannerConfig(method=method, batch=4, warm_start=2)
    robot = envs.ROBOTS["point_mass"]
    first = {}  # each device's first record: later steps start where the (maybe different) chosen plans led
    for device in ("cpu", "cuda"):
        env = envs.load("point_mass", "dynamic", task_kwargs={"random": 1})
        observation = env.reset().observation
        planner = make_planner(smoke_models["states"].to(device), config, [0])
        for _ in range(3):
            action = planner.act([observation])[0]
            assert isinstance(planner.last.plans, np.ndarray) and robot.actions.contains(action)
            if method != "mppi":
                np.testing.assert_allclose(
                    planner.last.plans[0, :, 0, :4], np.tile(observation["state"], (4, 1)), atol=1e-5
                )
            first.setdefault(device, planner.last)
            observation = env.step(action).observation
    if method == "diffuser":
        np.testing.assert_allclose(first["cuda"].plans, first["cpu"].plans, atol=1e-3)


@GPU
def test_reproduce_on_a_gpu_keys_its_cells_by_the_device_and_refuses_ray(smoke_models, tmp_path):
    from safediff.reproduce.driver import reproduce

    checkpoints = smoke_models["states"].diffusion_path.parent.parent
    config = tiny_reproduction(4, safety_methods=("feasible",), stress_scenarios=(), perturbations=())
    planner = PlannerConfig(batch=2, warm_start=2)
    with pytest.raises(ValueError, match="device cuda plans on this machine's GPU, ray on the cluster's CPUs"):
        reproduce(config, tmp_path / "ray", checkpoints, planner, progress=False, ray="local", device="cuda")
    assert not (tmp_path / "ray").exists()
    reproduce(config, tmp_path / "gpu", checkpoints, planner, progress=False, device="cuda")
    cells = [json.loads(path.read_text()) for path in (tmp_path / "gpu" / "runs").glob("*.json")]
    assert cells and all(cell["key"]["device"] == "cuda" and cell["device"].startswith("cuda") for cell in cells)
    assert json.loads((tmp_path / "gpu" / "reproduce.json").read_text())["device"] == "cuda"
