"""The core imports no numpy and no bus library; the CLI imports a backend only when used."""

import subprocess
import sys

FORBIDDEN = ("numpy", "scipy", "can", "cantools", "pymavlink", "matplotlib")


def imported_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_core_needs_only_the_standard_library_and_yaml():
    modules = imported_after(
        "import ppc_embedded, ppc_embedded.law, ppc_embedded.controller, ppc_embedded.stages"
    )
    assert not {m.split(".")[0] for m in modules} & set(FORBIDDEN)


def test_law_and_controller_import_only_the_standard_library():
    import ast
    from pathlib import Path

    import ppc_embedded

    allowed = {"__future__", "math", "typing", "enum", "time", "collections", "dataclasses"}
    package = Path(ppc_embedded.__file__).parent
    core = ["law.py", "controller.py", "parameters.py", "status.py"]
    core += [f"stages/{path.name}" for path in (package / "stages").glob("*.py")]
    for name in core:
        tree = ast.parse((package / name).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                roots = {(node.module or "").split(".")[0]}
            else:
                continue
            assert roots <= allowed | {"ppc_embedded"}, (name, roots)


def test_cli_parser_does_not_import_bus_backends():
    modules = imported_after(
        "from ppc_embedded.cli import build_parser; build_parser(['simulate', 'x.yaml'])"
    )
    assert not {m.split(".")[0] for m in modules} & {"can", "cantools", "pymavlink"}


BLOCK = """
import sys

class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)

sys.meta_path.insert(0, Blocker())
from ppc_embedded.cli import main
sys.exit(main({argv!r}))
"""


def run_without(blocked: set[str], argv: list[str]) -> subprocess.CompletedProcess:
    """``ppc ARGV`` in a fresh interpreter in which ``blocked`` modules cannot be imported."""
    from pathlib import Path

    code = BLOCK.format(blocked=blocked, argv=argv)
    root = Path(__file__).resolve().parents[1]
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=root
    )


SIM = {"numpy", "scipy", "matplotlib", "dask", "distributed", "pyarrow"}
CAN_NODE = ["node", "can", "--config", "config/ir_robots_50hz.yaml", "--vehicle", "1"]
CAN_NODE += ["--interface", "virtual", "--channel", "ppc-layering", "--duration", "0.3"]


def test_a_can_node_starts_with_only_the_can_extra():
    """What `pip install ppc-embedded[can]` gives: no numpy, no simulator, no pymavlink."""
    result = run_without(SIM | {"pymavlink"}, CAN_NODE)
    assert result.returncode == 0, result.stderr
    assert "verdict.json: OK at 50 Hz" in result.stderr and "stopped after" in result.stderr


def test_a_mavlink_node_starts_with_only_the_mavlink_extra():
    argv = ["node", "mavlink", "--config", "config/ir_robots_50hz.yaml", "--vehicle", "1"]
    argv += ["--url", "udpout:127.0.0.1:9", "--duration", "0.3"]
    result = run_without(SIM | {"can", "cantools", "msgpack"}, argv)
    assert result.returncode == 0, result.stderr
    assert "verdict.json: OK at 50 Hz" in result.stderr


def test_a_missing_bus_extra_is_one_line_naming_it():
    result = run_without({"can"}, CAN_NODE)
    assert result.returncode == 2
    assert result.stderr == "ppc: can is not installed: pip install 'ppc-embedded[can]'\n"
    result = run_without({"pymavlink"}, ["node", "mavlink", "--config", "x.yaml"])
    assert result.stderr == (
        "ppc: pymavlink is not installed: pip install 'ppc-embedded[mavlink]'\n"
    )


def test_check_simulate_without_the_sim_extra_is_one_line_naming_it():
    result = run_without(SIM, [*CAN_NODE, "--check-simulate"])
    assert result.returncode == 2
    assert result.stderr.splitlines()[-1] == (
        "ppc: numpy is not installed: pip install 'ppc-embedded[sim]'"
    )
    assert "Traceback" not in result.stderr
