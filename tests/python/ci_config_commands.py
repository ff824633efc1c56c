"""The shell commands a CI engine would run for a campaign configuration in docs/campaign/,
as JSON: each share job's environment and steps, and the merge job's.

    python3 ci_config_commands.py github|gitlab|kubernetes FILE

Read with PyYAML, as the engines read YAML; the expressions GitHub Actions substitutes
(`${{ matrix.share }}`) are substituted here; an expression this script does not know is an
error rather than left in a command.
"""

import json
import re
import sys

import yaml


def github(docs):
    workflow = docs[0]
    env = {k: str(v) for k, v in workflow.get("env", {}).items()}

    def steps(job, share):
        out = []
        for step in job["steps"]:
            if "run" not in step:
                continue  # actions (checkout, toolchain, artifacts): the test has their effect
            text = re.sub(r"\$\{\{\s*matrix\.share\s*\}\}", str(share), step["run"])
            if "${{" in text:
                sys.exit(f"an expression this script does not substitute: {text!r}")
            out.append(text)
        return out

    share_job = workflow["jobs"]["share"]
    shares = [
        {"env": env, "steps": steps(share_job, share)}
        for share in share_job["strategy"]["matrix"]["share"]
    ]
    merge_job = workflow["jobs"]["merge"]
    assert merge_job["needs"] == "share", merge_job["needs"]
    return shares, {"env": env, "steps": steps(merge_job, None)}


def gitlab(docs):
    config = docs[0]
    share_job = config["campaign-share"]
    total = int(share_job["parallel"])
    shares = [
        # GitLab runs a job's script lines in one shell, stopping at the first that fails.
        {"env": {"CI_NODE_INDEX": str(k), "CI_NODE_TOTAL": str(total)}, "steps": ["\n".join(share_job["script"])]}
        for k in range(1, total + 1)
    ]
    merge_job = config["campaign-merge"]
    return shares, {"env": {}, "steps": ["\n".join(merge_job["script"])]}


def kubernetes(docs):
    share_job, merge_job = docs
    spec = share_job["spec"]
    assert spec["completionMode"] == "Indexed", spec
    container = spec["template"]["spec"]["containers"][0]
    env = {e["name"]: e["value"] for e in container.get("env", [])}
    assert container["command"] == ["/bin/sh", "-c"], container["command"]
    shares = [
        {"env": {**env, "JOB_COMPLETION_INDEX": str(index)}, "steps": container["args"]}
        for index in range(int(spec["completions"]))
    ]
    merge = merge_job["spec"]["template"]["spec"]["containers"][0]
    assert merge["command"] == ["/bin/sh", "-c"], merge["command"]
    return shares, {"env": {}, "steps": merge["args"]}


def main():
    kind, path = sys.argv[1], sys.argv[2]
    with open(path) as file:
        docs = list(yaml.safe_load_all(file))
    shares, merge = {"github": github, "gitlab": gitlab, "kubernetes": kubernetes}[kind](docs)
    json.dump({"shares": shares, "merge": merge}, sys.stdout)


main()
