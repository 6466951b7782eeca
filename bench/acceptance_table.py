"""Every metric for every preset, rate and experiment, through the whole stack (lockstep).

    .venv/bin/python bench/acceptance_table.py [--markdown]

Each row is one `hil run NAME --preset P --rate R --json --no-record` (the controller over the
bus contract against the simulated node, with a live calibration on the rig's fixture).
"""
import json
import subprocess
import sys

RUNS = [("paper", 60), ("default", 1000), ("default", 120)]
EXPERIMENTS = ["fig7-1n", "fig7", "fig7-10n", "fig8", "fig9", "fig10"]
KEYS = {
    "fig7": ("rise_s", "overshoot_pct", "ss_max_err_N", "contact_lost_s"),
    "fig8": ("max_err_moving_N", "max_err_moving_incl_edges_N", "max_err_after_N", "contact_lost_s"),
    "fig9": ("pos_rms_m", "pos_max_m", "coupling_m", "force_err_settled_N", "contact_lost_s"),
    "fig10": ("rms_err_N", "max_err_N", "contact_lost_s"),
}


def run(name: str, preset: str, rate: float) -> dict:
    out = subprocess.run([sys.executable, "-m", "hybrid_hil.hil.cli", "run", name, "--preset", preset, "--rate", str(rate),
                          "--json", "--no-record"], capture_output=True, text=True, timeout=600)
    if not out.stdout.strip():
        return {"status": f"failed: {out.stderr.strip()[-200:]}", "metrics": {}}
    return json.loads(out.stdout)


def main() -> None:
    md = "--markdown" in sys.argv
    if md:
        print("| preset @ rate | experiment | status | metrics |\n| --- | --- | --- | --- |")
    for preset, rate in RUNS:
        for name in EXPERIMENTS:
            s = run(name, preset, rate)
            family = name.split("-")[0]
            m = s.get("metrics", {})
            cells = ", ".join(f"{k} {m[k]:.4g}" for k in KEYS[family] if k in m)
            status = s["status"] if s["status"] == "completed" else s["status"][:60]
            if md:
                print(f"| {preset} @ {rate:g} Hz | {name} | {status} | {cells} |")
            else:
                print(f"{preset:8s} {rate:6g} Hz  {name:9s} {status:40s} {cells}")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
