"""BrickConfig: defaults, TOML, clear errors, build_world."""

from __future__ import annotations

import numpy as np
import pytest

from emulator import BrickConfig, VirtualBrick
from emulator.config import ConfigError, build_world


def test_default_is_the_retail_kit():
    cfg = BrickConfig.default()
    assert {p: c.kind for p, c in cfg.motors.items()} == {0: "motor", 1: "motor", 2: "motor"}
    assert {p: c.kind for p, c in cfg.sensors.items()} == {1: "touch", 2: "sound", 3: "light", 4: "ultrasonic"}
    assert cfg.plant == "motors" and cfg.sleep_minutes == 10
    world = build_world(cfg, np.random.default_rng(0))
    assert sorted(world.motors) == [0, 1, 2]
    assert sorted(world.devices) == [0, 1, 2, 3]
    assert type(world.devices[3]).__name__ == "UltrasonicSensor"


def test_from_toml(tmp_path):
    path = tmp_path / "brick.toml"
    path.write_text('''
name = "Lab7"
bt_address = "00:16:53:01:02:03"
sleep_minutes = 0
link = "bluetooth"
[motors.C]
kind = "none"
[motors.a]
params = { backlash_deg = 1.0 }
kind = "motor"
[sensors.1]
kind = "gyro"
[sensors.2]
kind = "none"
[battery]
open_circuit_mv = 8000.0
[[events]]
t_s = 3.0
until_s = 5.0
port = "B"
torque_nm = 0.1
kind = "friction"
[programs]
"echo.rxe" = "echo"
''')
    cfg = BrickConfig.from_toml(path)
    assert cfg.name == "Lab7" and cfg.sleep_minutes == 0 and cfg.link == "bluetooth"
    assert cfg.motors[2].kind == "none" and cfg.motors[0].params == {"backlash_deg": 1.0}
    assert cfg.sensors[1].kind == "gyro" and 3 not in cfg.sensors
    assert cfg.events[0].port == 1 and cfg.events[0].until_s == 5.0
    b = VirtualBrick(cfg)
    assert sorted(b.world.motors) == [0, 1]
    assert b.comm.bt_address == "00:16:53:01:02:03"
    assert b.loader.store.get("echo.rxe") is not None
    assert abs(b.world.battery.voltage_mv - 8000) < 200


@pytest.mark.parametrize("text,needle", [
    ('colour = "red"', "unknown key 'colour'"),
    ('plant = "tank"', "plant='tank'"),
    ('[motors.D]\nkind = "motor"', "motors.D"),
    ('[motors.A]\nkind = "servo"', "motors.A.kind='servo'"),
    ('[sensors.5]\nkind = "touch"', "sensors.5"),
    ('[sensors.1]\nkind = "laser"', "sensors.1.kind='laser'"),
    ('[sensors.1]\nkind = "touch"\ncolour = 1', "sensors.1.colour"),
    ('[battery]\nvolts = 9', "battery.volts"),
    ('[[events]]\nt_s = 1\nuntil_s = 0\nport = "A"\ntorque_nm = 0.1', "events[0].until_s"),
    ('[[events]]\nt_s = 1\nuntil_s = 2\nport = "Q"\ntorque_nm = 0.1', "events[0].port='Q'"),
    ('[[events]]\nt_s = 1\nport = "A"\ntorque_nm = 0.1', "missing key 'until_s'"),
    ('name = "a name that is too long"', "name="),
    ('bt_address = "xx"', "bt_address='xx'"),
    ('sleep_minutes = -1', "sleep_minutes=-1"),
    ('link = "wifi"', "link='wifi'"),
    ('name = ', "not valid TOML"),
])
def test_errors_name_the_key(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        BrickConfig.from_toml(path)
    assert needle in str(exc.value) and str(path) in str(exc.value)


def test_bad_motor_param_is_named():
    cfg = BrickConfig.from_dict({"motors": {"A": {"kind": "motor", "params": {"wobble": 1}}}})
    with pytest.raises(ConfigError, match="motors.A.params.wobble"):
        build_world(cfg, np.random.default_rng(0))


def test_nxtway_and_cart_plants():
    b = VirtualBrick(BrickConfig(plant="nxtway", sensors={1: BrickConfig().sensors[1]}))
    assert sorted(b.world.motors) == [0, 1, 2] and b.world.plant is not None
    c = VirtualBrick(BrickConfig(plant="cart", plant_params={"pendulum_length_m": 0.5}))
    assert c.world.plant.params.pendulum_length_m == 0.5


def test_torque_event_slows_the_motor():
    from emulator.config import TorqueEvent

    def speed(cfg):
        b = VirtualBrick(cfg)
        b.handle(bytes.fromhex("000401320100002000000000"))  # SetOutputState B, power 50, MOTORON, RUNNING
        b.run_for(1000)
        a0 = b.world.motors[1].angle_deg
        b.run_for(500)
        return b.world.motors[1].angle_deg - a0

    free = speed(BrickConfig())
    held = speed(BrickConfig(events=[TorqueEvent(0.5, 5.0, 1, 0.1, "friction")]))
    assert held < 0.8 * free
