"""The paper's rate loop at 250 Hz on the 30 N airframe: what the unit tests of the paper-era
mechanisms (the rate contract and its ramp, the ideal plant, the predictor, the PID option, the
wire rates at 250 Hz) were written for. The default mission flies stock PX4 (issue 11); these
tests pin the paper's loop explicitly so that they keep testing what they name."""

PAPER_PLANT = {"rate_controller": "paper", "control_rate_hz": 250, "ekf_rate_hz": 250.0}
PAPER_CONTROLLER = {"telemetry_rate_hz": 250.0}
PAPER_VEHICLE = {"max_thrust_n": 30.0}
PAPER_TOML = ('rate_controller = "paper"\ncontrol_rate_hz = 250\nekf_rate_hz = 250.0\n',
              'telemetry_rate_hz = 250.0\n')


def paper_loop(mission):
    """The mission with the paper's rate loop at 250 Hz and the 30 N vehicle."""
    return (mission.replace("plant", **PAPER_PLANT).replace("vehicle", **PAPER_VEHICLE)
            .replace("controller", **PAPER_CONTROLLER))


def paper_loop_text(text: str) -> str:
    """The same for a mission file's text (its [plant] and [vehicle] sections exist)."""
    import re
    text = re.sub(r"^max_thrust_n\s*=.*$", "max_thrust_n = 30.0", text, flags=re.M)
    text = re.sub(r"^rate_controller\s*=.*\n", "", text, flags=re.M)
    text = re.sub(r"^control_rate_hz\s*=.*\n", "", text, flags=re.M)
    text = re.sub(r"^ekf_rate_hz\s*=.*\n", "", text, flags=re.M)
    text = re.sub(r"^telemetry_rate_hz\s*=.*\n", "", text, flags=re.M)
    text = text.replace("[plant]\n", "[plant]\n" + PAPER_TOML[0], 1)
    return text.replace("[controller]\n", "[controller]\n" + PAPER_TOML[1], 1)
