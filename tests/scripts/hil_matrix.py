#!/usr/bin/env python3
"""Hardware in the loop without the hardware: every controller through the
real NXT driver and a simulated brick (`live --camera sim --cart nxt:sim`),
over each link timing, at 7.4 V (from an ideal battery, and from tired cells
that sag as the motors pull), and on a heavier cart with a shorter rod,
without and with a LEGO drive train's dry friction (stated, so compensated).
Prints a Markdown table of the true θ from each run's MCAP (`/pendulum/truth`),
and one of what `live` predicted for each run before its motors moved (the
camera-in-the-loop simulator with the link as the driver measured it).

    target/pyenv/bin/python tests/scripts/hil_matrix.py [--duration 20] [--out DIR]

Each run is real time: 28 runs of 20 s take about 13 minutes.
"""
import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile

from mcap.reader import make_reader

HEAVY = "M = 1.0\nm = 0.1215\nl = 0.403\nI = 0.00151\nb = 0.7672\ng = 9.8\n"
# (name, cart, the plant given with --params, as the loop and the physics both take it)
CASES = [
    ("instant, 9 V", "nxt:sim?link=instant", None),
    ("Bluetooth (30 ms), 9 V", "nxt:sim?link=bluetooth", None),
    ("Bluetooth in 50 ms bursts, 9 V", "nxt:sim?link=bursts", None),
    ("Bluetooth, 7.4 V", "nxt:sim?link=bluetooth&battery=7.4", None),
    ("Bluetooth, 7.4 V through 2.5 Ω (tired cells)", "nxt:sim?link=bluetooth&battery=7.4&battery_ohm=2.5", None),
    ("heavier cart, shorter rod, Bluetooth, 7.8 V", "nxt:sim?link=bluetooth&battery=7.8", ("heavy", HEAVY)),
    ("heavier cart with 1.4 N of dry friction (stated), Bluetooth, 7.8 V", "nxt:sim?link=bluetooth&battery=7.8", ("heavy-dry", HEAVY + "coulomb = 1.4\n")),
]
CONTROLLERS = ["pd", "pid", "fuzzy", "fuzzy-pid"]
LEAD_S = 1.0


def truth(path):
    with open(path, "rb") as f:
        # the physics' dense stream: the frames' own truths carry `frame`
        msgs = (json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/pendulum/truth"]))
        return [d for d in msgs if d.get("frame") is None]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", default=None, help="keep the recordings here")
    ap.add_argument("--bin", default=os.path.join(os.path.dirname(__file__), "../../target/release/pendulum"))
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="hil-")
    os.makedirs(out, exist_ok=True)
    print(f"| case | {' | '.join(CONTROLLERS)} |")
    print("|---|" + "---|" * len(CONTROLLERS))
    predicted = []
    for name, cart, plant in CASES:
        cells = []
        guesses = []
        params = None
        if plant:
            params = os.path.join(out, f"{plant[0]}.toml")
            with open(params, "w") as f:
                f.write(plant[1])
        for c in CONTROLLERS:
            mcap = os.path.join(out, f"{c}_{cart.split('?')[1].replace('&', '_').replace('=', '')}{'_' + plant[0] if plant else ''}.mcap")
            args = [a.bin, "live", "--camera", "sim", "--cart", cart, "--controller", c, "--latency-ms", "30", "--sim-drop-rate", "0.05",
                    "--sim-theta0", "0.0524", "--duration", str(a.duration), "--mcap", mcap]
            if params:
                args += ["--params", params]
            run = subprocess.run(args, capture_output=True, text=True)
            line = next((l for l in run.stderr.splitlines() if l.startswith("predicted for this plant")), "")
            m = re.search(r"\(encoder every ([0-9.]+) ms, ([0-9.]+) ms late; motors at ([0-9.]+) V\).*θ RMS ([0-9.]+)°.*?(up to ([0-9.]+)|of ([0-9.]+) N·s or more)", line)
            guesses.append(f"{m[4]}°, {m[6] or m[7] + '+'} N·s ({m[1]} ms, {m[3]} V)" if m else "no prediction")
            if run.returncode != 0 or "duration reached" not in run.stderr:
                cells.append("stopped: " + run.stderr.strip().splitlines()[-1][:60])
                continue
            th = truth(mcap)
            deg = [math.degrees(m["theta"]) for m in th]
            # live's clock reads LEAD_S at the first frame: the run is [LEAD_S, LEAD_S + duration]
            late = [math.degrees(m["theta"]) for m in th if m["t"] > LEAD_S + a.duration / 2]
            rms = math.sqrt(sum(v * v for v in deg) / len(deg))
            late_rms = math.sqrt(sum(v * v for v in late) / len(late))
            cells.append(f"{rms:.2f}° ({late_rms:.3f}°)")
        print(f"| {name} | {' | '.join(cells)} |", flush=True)
        predicted.append(f"| {name} | {' | '.join(guesses)} |")
    print(f"\nθ RMS over the whole run from 3° (over its second half); recordings in {out}", file=sys.stderr)
    print("\nPredicted before the motors moved: θ RMS over 10 s from 3°, the largest push on the cart recovered (the encoder's period and the battery the driver measured):\n")
    print(f"| case | {' | '.join(CONTROLLERS)} |")
    print("|---|" + "---|" * len(CONTROLLERS))
    print("\n".join(predicted))


if __name__ == "__main__":
    main()
