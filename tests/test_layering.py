"""The core imports no numpy and no bus library; the CLI imports a backend only when used."""

import subprocess
import sys

FORBIDDEN = ("numpy", "scipy", "can", "cantools", "pymavlink", "matplotlib")


def imported_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_core_needs_only_the_standard_library_and_yaml():
    modules = imported_after("import ppc_embedded, ppc_embedded.law, ppc_embedded.controller")
    assert not {m.split(".")[0] for m in modules} & set(FORBIDDEN)


def test_law_and_controller_import_only_the_standard_library():
    import ast
    from pathlib import Path

    import ppc_embedded

    allowed = {"__future__", "math", "typing", "enum", "time", "collections", "dataclasses"}
    for name in ("law.py", "controller.py"):
        tree = ast.parse((Path(ppc_embedded.__file__).parent / name).read_text())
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
