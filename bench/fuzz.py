"""The gateway's fuzz targets (issue 16), run far longer than `make test` runs them: the
WebSocket's ClientMessages, the coordinator's FrameResults, and the REST bodies and query strings
(tests/python/test_fuzz_gateway*.py), each from real captured messages, for many more mutants
(--iterations) from a seed (--seed, else RENDASUNDER_FUZZ_SEED). Prints, per target, the mutants
run, the time and the rate (the capture and start-up included), and the failing cases if any;
exits non-zero when a target fails. The cluster's own decoders are fuzzed by
rendasunder_cluster_tests (bench/run.sh runs both).
"""
import argparse
import os
import subprocess
import sys
import time

from common import ROOT, command_text

TESTS = ROOT / "tests" / "python"
# Mutants per target by default, about two minutes each on a 2-core machine.
TARGETS = {
    "websocket": ("test_fuzz_gateway.py::"
                  "test_mutated_client_messages_get_a_coded_error_and_never_break_the_gateway", 30000),
    "frame_results": ("test_fuzz_gateway_results.py::"
                      "test_mutated_frame_results_never_break_the_gateway", 8000),
    "rest": ("test_fuzz_gateway_rest.py::test_mutated_request_bodies_get_a_coded_error", 5000),
}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    # Not RENDASUNDER_FUZZ_ITERATIONS from the environment: the cluster's fuzzers take millions.
    p.add_argument("--iterations", type=int, default=0,
                   help="mutants per target (default: each target's own, about two minutes)")
    p.add_argument("--seed", type=int, default=int(os.environ.get("RENDASUNDER_FUZZ_SEED", 16)))
    p.add_argument("--targets", default=",".join(TARGETS), help=f"comma separated, of {', '.join(TARGETS)}")
    a = p.parse_args()
    failed = []
    for name in a.targets.split(","):
        test, default = TARGETS[name]
        n = a.iterations or default
        env = {**os.environ, "RENDASUNDER_FUZZ_ITERATIONS": str(n), "RENDASUNDER_FUZZ_SEED": str(a.seed)}
        cmd = [os.path.abspath(sys.executable), "-m", "pytest", "-q", "-p", "no:cacheprovider", str(TESTS / test)]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        outcome = "passed" if r.returncode == 0 else "FAILED"
        print(f"fuzz {name}: {n} mutants, seed {a.seed}, {seconds:.0f} s ({n / seconds:.0f} a second), "
              f"{outcome}", flush=True)
        if r.returncode:
            failed.append(name)
            cases = [ln.strip() for ln in r.stdout.splitlines() if "RENDASUNDER_FUZZ_SEED=" in ln]
            print("\n".join(cases[:20]) or r.stdout[-3000:], flush=True)
        print("  reproduce: RENDASUNDER_FUZZ_ITERATIONS={} RENDASUNDER_FUZZ_SEED={} {}".format(
            n, a.seed, command_text(cmd)), flush=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
