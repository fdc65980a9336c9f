"""Several instances, two builds of the same FMU, and a user's FMU with clashing names."""

from __future__ import annotations

import shutil
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import FMI_OK
from pythonfmu.builder import FmuBuilder

from wmr_fmu import fmubuild
from wmr_fmu.model.robot import PlantModel, RobotParameters
from wmr_fmu.model.trajectory import Circle


def test_instances_of_one_fmu_are_independent(built_fmus, fmu_instance) -> None:
    commands = [(0.2, 0.5), (0.1, -1.0), (0.0, 0.0)]
    instances = [fmu_instance(built_fmus["WmrPlant"], name=f"plant{i}") for i in range(3)]
    models = [PlantModel(RobotParameters(mass=m), "kinematic") for m in (10.0, 11.0, 12.0)]
    for inst, mass in zip(instances, (10.0, 11.0, 12.0), strict=True):
        assert inst.initialize(mass=mass, substeps=2) == FMI_OK
    for _ in range(5):  # interleaved stepping
        for inst, model, (v, w) in zip(instances, models, commands, strict=True):
            inst.set(v_cmd=v, omega_cmd=w)
            assert inst.step(0.01) == FMI_OK
            model.step(0.01, v, w, substeps=2)
    for inst, model in zip(instances, models, strict=True):
        assert [inst.get(n) for n in ("x_b", "y_b", "theta")] == model.state[:3]
    # Freeing one instance leaves the others working.
    instances[0].free()
    assert instances[1].step(0.01) == FMI_OK and instances[2].step(0.01) == FMI_OK


def test_instances_of_different_fmus_together(built_fmus, fmu_instance) -> None:
    instances = {name: fmu_instance(path) for name, path in built_fmus.items()}
    for inst in instances.values():
        assert inst.initialize() == FMI_OK
    for inst in instances.values():
        assert inst.step(0.001) == FMI_OK


def _modified_model(tmp_path: Path) -> Path:
    """A copy of the model package whose circle is shifted by 1000 px: "version 2"."""
    model_dir = tmp_path / "model_v2"
    shutil.copytree(fmubuild.MODEL_DIR, model_dir,
                    ignore=shutil.ignore_patterns("__pycache__"))
    source = (model_dir / "trajectory.py").read_text()
    marked = source.replace("(self.center_u + au * s, ", "(self.center_u + 1000.0 + au * s, ")
    assert marked != source
    (model_dir / "trajectory.py").write_text(marked)
    return model_dir


def test_two_versions_of_the_same_fmu_run_their_own_code(
    built_fmus, fmu_instance, tmp_path: Path
) -> None:
    v2 = fmubuild.build_fmu("ImageTrajectory", tmp_path / "v2", model_dir=_modified_model(tmp_path))
    assert fmubuild.build_record(v2)["module"] != fmubuild.build_record(
        built_fmus["ImageTrajectory"])["module"]
    # Both loaded in this process, which has also imported the real wmr_fmu.model.
    first = fmu_instance(built_fmus["ImageTrajectory"])
    second = fmu_instance(v2)
    first_again = fmu_instance(built_fmus["ImageTrajectory"])
    for inst in (first, second, first_again):
        assert inst.initialize() == FMI_OK
    circle = Circle()
    for _ in range(3):
        for inst in (first, second, first_again):
            assert inst.step(0.1) == FMI_OK
        u = circle.evaluate(first.time)[0][0]
        assert first.get("u_d") == u
        assert first_again.get("u_d") == u
        assert second.get("u_d") == u + 1000.0


USER_SCRIPT = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

from model.trajectory import constant_u


class ImageTrajectory(Fmi2Slave):
    """A user's FMU with our FMU's name and script module name, bundling a package "model"."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u_d = constant_u()
        self.register_variable(Real("u_d", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
'''


def test_user_fmu_with_clashing_module_names(built_fmus, fmu_instance, tmp_path: Path) -> None:
    """A user's pythonfmu FMU with our FMU's name, whose script module is ImageTrajectory and
    which bundles a top-level package ``model`` (our script's stem and our model package's
    name), loaded before and after ours in one process: each runs its own code."""
    src = tmp_path / "user"
    package = src / "model"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "trajectory.py").write_text("def constant_u():\n    return -42.0\n")
    script = src / "ImageTrajectory.py"
    script.write_text(textwrap.dedent(USER_SCRIPT))
    user_fmu = FmuBuilder.build_FMU(script, dest=tmp_path / "user_build", project_files=[package])
    for name in ("ImageTrajectory", "model", "model.trajectory"):  # as in a fresh host process
        sys.modules.pop(name, None)
    user = fmu_instance(user_fmu)
    ours = fmu_instance(built_fmus["ImageTrajectory"])
    user_again = fmu_instance(user_fmu)
    for inst in (user, ours, user_again):
        assert inst.initialize() == FMI_OK
        assert inst.step(0.1) == FMI_OK
    assert ours.get("u_d") == Circle().evaluate(ours.time)[0][0]
    assert user.get("u_d") == user_again.get("u_d") == -42.0


@pytest.mark.parametrize("name", ["ImageTrajectory"])
def test_rebuilt_fmu_loads_in_the_building_process(fmu_instance, tmp_path: Path, name) -> None:
    """The build imports a staged copy; an FMU built here must still load its own resources."""
    path = fmubuild.build_fmu(name, tmp_path)
    inst = fmu_instance(path)
    assert inst.initialize() == FMI_OK and inst.step(0.01) == FMI_OK


def test_noisy_cameras_interleaved_keep_their_own_generators(built_fmus, fmu_instance) -> None:
    def sequence(instances, seed_of) -> dict[str, list[float]]:
        seen: dict[str, list[float]] = {name: [] for name in instances}
        for name, inst in instances.items():
            assert inst.initialize(noise_std=1.0, noise_seed=seed_of[name], x_p=0.4,
                                   y_p=0.1) == FMI_OK
        for _ in range(5):
            for name, inst in instances.items():
                seen[name].append(inst.get("u"))
                assert inst.step(0.01) == FMI_OK
        return seen

    alone = sequence({"a": fmu_instance(built_fmus["CameraSensor"])}, {"a": 1})["a"]
    together = sequence(
        {n: fmu_instance(built_fmus["CameraSensor"], name=n) for n in ("a", "b", "c")},
        {"a": 1, "b": 2, "c": 1},
    )
    assert together["a"] == together["c"] == alone
    assert together["b"] != alone
