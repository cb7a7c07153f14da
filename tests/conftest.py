from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def linear_vehicle_params():
    """The paper's vehicle with every nonlinearity switched off."""
    from vehicle_fmu import VehicleParams
    return VehicleParams(beta1=0.0, beta2=0.0, beta3=0.0, beta4=0.0, damper_exponent=1.0)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Both FMUs, built once per test session."""
    from master.export.build import build_fmus
    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out)
    return out


@pytest.fixture(scope="session")
def fmus(fmu_dir):
    return {"vehicle": fmu_dir / "Vehicle.fmu", "pavement": fmu_dir / "Pavement.fmu"}


@pytest.fixture(scope="session")
def unzipped(fmus, tmp_path_factory):
    from fmpy import extract
    return {name: extract(str(path), str(tmp_path_factory.mktemp(name)))
            for name, path in fmus.items()}


@pytest.fixture
def instance(fmus, unzipped):
    """open_instance(name) -> tests.fmi_instance.Instance, closed afterwards."""
    import gc
    from fmi_instance import Instance
    opened = []

    def open_instance(name):
        inst = Instance(fmus[name], unzipped[name], name)
        opened.append(inst)
        return inst

    yield open_instance
    for inst in opened:
        inst.close()
    gc.collect()
