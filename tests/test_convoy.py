"""Several vehicles on one pavement (issue 14, item 4; docs/MODEL.md section 12):
superposition on the linear system, the configuration's [[vehicle]] array
and its bad input, and the reference solver against the co-simulation of
N Vehicle.fmu instances with one Pavement.fmu."""
import json

import numpy as np
import pytest

from master.cli import main
from master.config import VEHICLE_LIST, config_from_values, load_config
from master.reference import ReferenceSolver, run_reference
from master.results import Recorder, vehicle_columns, vehicle_rows
from pavement_fmu import Pavement, PavementParams
from vehicle_fmu import Vehicle
from vrcommon.errors import ParameterError

#: every nonlinearity of the vehicle and of the pavement off
LINEAR = dict(beta1=0.0, beta2=0.0, beta3=0.0, beta4=0.0, damper_exponent=1.0,
              beta5=0.0, beta6=0.0, beta7=0.0, viscoelastic=False)
SMALL = dict(NM=60, NN=8, duration=0.3, run_in=0.1, preroll=0.5)


def convoy_config(positions, **overrides):
    """The paper's configuration with one vehicle per centre-of-mass position
    x0 (m), in a [[vehicle]] array (a single position: the [vehicle] table)."""
    values = load_config(overrides=overrides).flat()
    if len(positions) == 1:
        values["x0"] = positions[0]
    else:
        values[VEHICLE_LIST] = [dict(x0=x) for x in positions]
    return config_from_values(values)


@pytest.mark.parametrize("fast_kernel", [True, False])
def test_the_plate_under_two_vehicles_is_the_sum_of_each_alone(fast_kernel):
    """The elastic plate with no nonlinear term is linear: under prescribed
    moving tire forces of two vehicles (one lane: the fused kernel loads
    them by track) its modal state and deflections are the sums of those
    under each vehicle alone, to round-off (static tail on: R is linear in
    the forces too)."""
    params = PavementParams(NM=60, NN=8, beta5=0.0, beta6=0.0, beta7=0.0, viscoelastic=False,
                            fast_kernel=fast_kernel)
    vehicles = [Vehicle(), Vehicle()]
    shift = np.array([0.0, 0.0, 0.0, 0.0, -20.0, -20.0, -20.0, -20.0])
    both, alone = Pavement(params, tires=8), [Pavement(params), Pavement(params)]
    # the tail's R of the eight tires, for each vehicle's share at the other's
    probe = Pavement(params, tires=8)
    dt, rng = 5e-4, np.random.default_rng(3)
    amplitude = rng.uniform(1e3, 3e3, 8)

    def inputs(t):
        x, y, vx = vehicles[0].contact_positions(t)
        x8, y8, vx8 = np.tile(x, 2) + shift, np.tile(y, 2), np.tile(vx, 2)
        return amplitude * np.sin(30.0 * t + np.arange(8)), x8, y8, vx8

    force, x, y, vx = inputs(0.0)
    both.start(force, x, y)
    for k, pav in enumerate(alone):
        pav.start(force[4 * k:4 * k + 4], x[4 * k:4 * k + 4], y[4 * k:4 * k + 4])
    worst_U = worst_w = 0.0
    for n in range(1, 101):
        force, x, y, vx = inputs(n * dt)
        both.predict(dt)
        _, _, w = both.contact(x, y, vx, force)
        both.accept(force, x, y)
        summed = np.zeros(8)
        for k, pav in enumerate(alone):
            part = slice(4 * k, 4 * k + 4)
            pav.predict(dt)
            pav.contact(x[part], y[part], vx[part], force[part])
            pav.accept(force[part], x[part], y[part])
            # this vehicle's deflection at all eight tires: its modes and its share of R F
            sx = np.sin(np.outer(x, pav.wavenumber_x))
            sy = np.sin(np.outer(y, pav.wavenumber_y))
            own = np.zeros(8)
            own[part] = force[part]
            summed += ((sx @ pav.state.z) * sy).sum(axis=1) + probe.contact_flexibility(x, y) @ own
        U = both.state.z
        worst_U = max(worst_U, np.abs(U - alone[0].state.z - alone[1].state.z).max()
                      / np.abs(U).max())
        worst_w = max(worst_w, np.abs(w - summed).max() / np.abs(w).max())
    assert worst_U < 1e-12 and worst_w < 1e-12, (worst_U, worst_w)


def alone_and_cross(config, other):
    """The run of the vehicle of ``config`` alone (its rows) and the
    deflection (m) it makes at each step under the tires of the vehicle
    ``other`` (VehicleParams): its retained modes there (the sines written
    out here) plus the static tail's share R F (R of the eight tires from an
    eight-tire pavement), shape (steps + 1, 4)."""
    solver = ReferenceSolver(config)
    pav, own = solver.pavement, solver.vehicle
    probe = Pavement(config.pavement, tires=8)
    watcher = Vehicle(other)
    steps = int(round(config.simulation.duration / solver.dt))
    recorder = Recorder(steps + 1)
    cross = []
    for n in range(steps + 1):
        if n:
            solver.step()
        solver.record(recorder)
        xo, yo, _ = watcher.contact_positions(solver.t)
        x, y, _ = own.contact_positions(solver.t)
        sx, sy = np.sin(np.outer(xo, pav.wavenumber_x)), np.sin(np.outer(yo, pav.wavenumber_y))
        R = probe.contact_flexibility(np.concatenate([xo, x]), np.concatenate([yo, y]))
        cross.append(((sx @ pav.state.z) * sy).sum(axis=1) + R[:4, 4:] @ solver.force)
    return recorder.rows(), np.array(cross)


def static_compliance(config):
    """The plate's static deflection (m/N) under a unit point load at the
    first vehicle's front-left tire: its retained modes and the static tail."""
    pav = Pavement(config.pavement)
    x, y, _ = Vehicle(config.vehicle).contact_positions(0.0)
    sx, sy = np.sin(np.outer(x, pav.wavenumber_x)), np.sin(np.outer(y, pav.wavenumber_y))
    retained = np.einsum("m,n,mn->", sx[0] ** 2, sy[0] ** 2, 1.0 / pav.modal_stiffness)
    return retained + pav.contact_flexibility(x, y)[0, 0]


def test_two_linear_vehicles_300_m_apart_respond_as_each_alone():
    """Two identical linear vehicles 300 m apart on the linear elastic plate.
    On a real plate they would not feel each other (the static influence
    decays like exp(-d / 0.5 m), and at 10 m/s the excitation is below the
    foundation's cut-on, so waves are evanescent); on the modal plate the
    retained modes are global, and what the static tail does not cancel of
    their ringing at 300 m, their dynamic share, reaches the other vehicle
    (docs/MODEL.md section 12.2, which derives it). So the test checks (a)
    that the convoy's deflection under each vehicle is its deflection alone
    plus exactly what the other vehicle alone makes there (an independent
    evaluation: the sines written out, and R), to the second order of the
    interaction (the vehicle's own answer to it, kt times the plate's
    compliance: 1.4 % for the rear tires, measured 1.2 %), and (b) that each vehicle's own responses move by no more
    than that interaction over the road's amplitude allows (1e-6 relative;
    measured 1e-7)."""
    front, rear = 450.0, 150.0
    cfg = dict(SMALL, **LINEAR)
    convoy = convoy_config([front, rear], **cfg)
    rows, summary = run_reference(convoy)
    alone = [alone_and_cross(convoy_config([x0], **cfg), convoy.vehicles[1 - k])
             for k, x0 in enumerate((front, rear))]
    compliance = static_compliance(convoy)
    for k in range(2):
        mine, (own, _), (_, cross_from_other) = vehicle_rows(rows, k + 1), alone[k], alone[1 - k]
        # (a) the pavement: w = w alone + the other's share there
        w = np.column_stack([mine[f"w{i}"] for i in range(1, 5)])
        w_alone = np.column_stack([own[f"w{i}"] for i in range(1, 5)])
        interaction = np.abs(cross_from_other).max()
        assert 0 < interaction < 1e-3 * np.abs(w_alone).max()
        # the second order: the vehicle's own forces answer the interaction by
        # kt times it, and the plate under them by its compliance; twice the
        # static compliance for the dynamic amplification
        second_order = 2.0 * Vehicle(convoy.vehicles[k]).kt.max() * compliance * interaction
        assert np.abs(w - w_alone - cross_from_other).max() < second_order
        # (b) the vehicle: its responses as alone, to the interaction's bound
        for name in vehicle_columns() + [f"Ft{i}" for i in range(1, 5)]:
            scale = max(np.abs(own[name]).max(), 1e-12)
            assert np.abs(mine[name] - own[name]).max() <= 1e-6 * scale, name
        window = own["time"] >= convoy.simulation.run_in - 1e-12
        assert summary["vehicles"][k]["MA1"] == pytest.approx(
            np.abs(own["ab"][window]).max(), rel=1e-6)


def test_a_convoy_reports_each_vehicle_and_the_pavement(tmp_path, capsys):
    """--json keeps MA1 (the largest over the vehicles) and MZr and adds
    ``vehicles``; the CSV has each vehicle's columns with its index."""
    config = tmp_path / "convoy.toml"
    config.write_text("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 260.0\nv = 12.0\n"
                      "[pavement]\nNM = 40\nNN = 4\n"
                      "[simulation]\nduration = 0.1\nrun_in = 0.05\npreroll = 0.5\n")
    out = tmp_path / "convoy.csv"
    assert main(["reference", "--config", str(config), "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    each = summary["vehicles"]
    assert len(each) == 2 and summary["MA1"] == max(e["MA1"] for e in each)
    assert summary["MZr"] == max(e["MZr"] for e in each)
    assert each[0]["MA1"] != each[1]["MA1"]
    header = out.read_text().splitlines()[0].split(",")
    assert header[:2] == ["time", "zb_1"] and "ab_2" in header and "Ft8" in header
    assert "ab" not in header and "w8" in header


def test_one_vehicle_table_is_a_convoy_of_one():
    """A [[vehicle]] array of one entry is the [vehicle] table: the same
    rows bit for bit (one vehicle is never wrapped)."""
    values = load_config(overrides=dict(NM=20, NN=3, duration=0.05, preroll=0.2,
                                        run_in=0.0)).flat()
    table = config_from_values(values)
    array = config_from_values(dict(values, **{VEHICLE_LIST: [dict(x0=values["x0"])]}))
    a, b = run_reference(table)[0], run_reference(array)[0]
    assert a.dtype.names == b.dtype.names
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name])


@pytest.mark.parametrize("text,words", [
    ("[vehicle]\nv = 10.0\n[[vehicle]]\nv = 12.0\n", "[[vehicle]] array and a [vehicle] table"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 284.0\n", "vehicles 1 and 2 overlap"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 250.0\nv = 20.0\n", "overlap"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 598.0\n", "vehicle 2 is off the plate"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\ny0 = 1.0\n", "vehicle 2 is off the plate"),
    ("[[vehicle]]\nx0 = 280.0\nspeed = 3.0\n", "unknown parameter 'speed' in [[vehicle]] 1"),
    ("[[vehicle]]\nx0 = 280.0\nE1 = 3e9\n", "it belongs in [pavement]"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 200.0\nm1 = -1.0\n", "vehicle 2: parameter m1"),
    ("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 200.0\n[pavement]\nstrain = true\n",
     "strain = true is for one vehicle"),
])
def test_bad_convoys_are_one_clear_line_and_status_2(tmp_path, capsys, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["reference", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vrcosim: error:") and words in err[0], err


def test_two_lanes_side_by_side_do_not_overlap():
    """Vehicles abreast in two lanes are no overlap; in one lane they are."""
    values = load_config().flat()
    values[VEHICLE_LIST] = [dict(x0=280.0, y0=6.0), dict(x0=280.0, y0=18.0)]
    assert [v.y0 for v in config_from_values(values).vehicles] == [6.0, 18.0]
    values[VEHICLE_LIST] = [dict(x0=280.0, y0=10.0), dict(x0=280.0, y0=13.0)]
    with pytest.raises(ParameterError, match="overlap"):
        config_from_values(values)


@pytest.fixture(scope="module")
def convoy_fmus(tmp_path_factory):
    """Vehicle.fmu and an eight-port Pavement.fmu (two vehicles), built once."""
    from master.export.build import build_fmus
    fmu_dir = tmp_path_factory.mktemp("convoy-fmus")
    build_fmus(fmu_dir, tires=8)
    return fmu_dir


@pytest.mark.fmu
def test_convoy_cosimulation_reproduces_the_reference(convoy_fmus):
    """Two vehicles 20 m apart: the reference solver and the co-simulation of
    two Vehicle.fmu with an eight-port Pavement.fmu (iterative, H = dt)."""
    from master.cosim import run_cosim
    fmu_dir = convoy_fmus
    config = convoy_config([280.0, 260.0], NM=40, NN=8, preroll=0.5, duration=0.05, run_in=0.0)
    ref_rows, ref = run_reference(config)
    rows, summary = run_cosim(config, "iterative", fmu_dir=fmu_dir)
    assert rows.dtype.names == ref_rows.dtype.names
    np.testing.assert_array_equal(rows["time"], ref_rows["time"])
    for name in rows.dtype.names[1:]:
        # roll is round-off (1e-19 rad) on this symmetric road: floor the
        # scale (measured: every other history within 1.0e-11 of its largest
        # magnitude, MA1 2e-12, MZr 3e-12)
        scale = max(np.abs(ref_rows[name]).max(), 1e-9)
        assert np.abs(rows[name] - ref_rows[name]).max() <= 1e-9 * scale, name
    for key in ("MA1", "MZr"):
        assert summary[key] == pytest.approx(ref[key], rel=1e-9)
    for mine, theirs in zip(summary["vehicles"], ref["vehicles"]):
        assert mine["MA1"] == pytest.approx(theirs["MA1"], rel=1e-9)


@pytest.mark.fmu
def test_a_pavement_fmu_with_other_tire_ports_is_refused(fmu_dir, tmp_path, capsys):
    """The four-port Pavement.fmu cannot carry a convoy of two: one line,
    status 2, saying how to build the right one."""
    config = tmp_path / "convoy.toml"
    config.write_text("[[vehicle]]\nx0 = 280.0\n[[vehicle]]\nx0 = 260.0\n"
                      "[pavement]\nNM = 20\nNN = 3\n[simulation]\nduration = 0.01\n"
                      "run_in = 0.0\npreroll = 0.0\n")
    assert main(["run", "--config", str(config), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has 4 tire ports" in err[0] and "need 8" in err[0], err


@pytest.mark.fmu
def test_the_ssp_export_carries_a_convoy(convoy_fmus, tmp_path_factory):
    """The SSP archive of two vehicles: one Vehicle.fmu for both instances,
    the eight-port Pavement.fmu, a parameter set per instance and every
    connection; fmpy's SSP loop runs it as our Jacobi master started as fmpy
    starts (its connectors at 0), and the start from the exported inputs
    is the start-up loop's, bit for bit."""
    import zipfile
    from fmpy.ssp.ssd import read_ssd
    from master.cosim import run_cosim
    from master.coupling import convoy_connections
    from master.export import toolchains
    fmu_dir = convoy_fmus
    config = convoy_config([280.0, 260.0], NM=40, NN=8, preroll=0.5, duration=0.02, run_in=0.0)
    ssp = toolchains.export_ssp(tmp_path_factory.mktemp("ssp") / "Convoy.ssp", config,
                                fmu_dir=fmu_dir)
    with zipfile.ZipFile(ssp) as zf:
        assert set(zf.namelist()) == {"SystemStructure.ssd", "resources/Vehicle.fmu",
                                      "resources/Pavement.fmu", "resources/Vehicle1.ssv",
                                      "resources/Vehicle2.ssv", "resources/Pavement.ssv"}
    ssd = read_ssd(str(ssp), validate=True)
    assert {(c.startElement, c.startConnector, c.endElement, c.endConnector)
            for c in ssd.system.connections} == {(c.source, c.output, c.target, c.input)
                                                 for c in convoy_connections(2)}
    rows = toolchains.simulate_ssp_fmpy(ssp)
    same_start, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir, start="fmpy-ssp")
    diff = toolchains.max_relative_difference(rows, same_start)
    assert max(diff.values()) <= 1e-9, max(diff, key=diff.get)
    loop, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir)
    generic, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir, start="generic")
    for name in loop.dtype.names:
        np.testing.assert_array_equal(generic[name], loop[name], err_msg=name)
