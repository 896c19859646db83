"""Issue 51's ManiSkill probe: run `dthrl eval` in this process exactly as the command line does,
and also record every macro step's outcome, which `dthrl eval --json` does not report.

    python docs/records/rearrange_maniskill_probe/probe.py STEPS_OUT.jsonl -- eval --checkpoint ... --json

Prints the command's own output (its --json line); writes one JSON line per macro step to STEPS_OUT
(seed, macro_action, primitive_success, failure_reason, duration in control steps, success, fail).
The recorder only reads `RearrangeEnv.step`'s info; it changes nothing the policy or the env does.
"""

import json
import sys

from policies.cli import main
from policies.core.rearrange_env import RearrangeEnv


def recording_steps(out_path: str):
    original_step, original_reset = RearrangeEnv.step, RearrangeEnv.reset
    sink = open(out_path, "w")
    current = {"seed": None}

    def reset(self, *, seed=None, options=None):
        current["seed"] = seed
        return original_reset(self, seed=seed, options=options)

    def step(self, action):
        result = original_step(self, action)
        info = result[-1]
        sink.write(json.dumps({"seed": current["seed"], "macro_action": info["macro_action"],
                               "primitive_success": info["primitive_success"],
                               "failure_reason": info["failure_reason"], "duration": info["duration"],
                               "success": info["success"], "fail": info["fail"]}, default=str) + "\n")
        return result

    RearrangeEnv.step, RearrangeEnv.reset = step, reset
    return sink


if __name__ == "__main__":
    steps_out, separator, *command = sys.argv[1:]
    assert separator == "--", "usage: probe.py STEPS_OUT.jsonl -- eval ..."
    sink = recording_steps(steps_out)
    try:
        code = main(command)
    finally:
        sink.close()
    sys.exit(code)
