"""Generate a Python SDK from openapi/openapi.json with openapi-python-client and check that
every operation became a module with its four functions (``sync``, ``sync_detailed``,
``asyncio``, ``asyncio_detailed``), named after its operationId.

    python tools/check_generated_client.py [--openapi openapi/openapi.json] [--tool PATH]

The tool is looked up as ``--tool``, else ``$IMUTWIN_OPENAPI_PYTHON_CLIENT``, else
``openapi-python-client`` on PATH. It is not a test dependency: it pins httpx below the
version the service runs with, so it lives in a virtual environment of its own
(``python -m venv /tmp/opc && /tmp/opc/bin/pip install openapi-python-client``).
Exit status 0: every operation generated; 1: some did not (listed); 2: no tool.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FUNCTIONS = {"sync", "sync_detailed", "asyncio", "asyncio_detailed"}
TOOL = "openapi-python-client"


def find_tool(explicit: str | None = None) -> str | None:
    return explicit or os.environ.get("IMUTWIN_OPENAPI_PYTHON_CLIENT") or shutil.which(TOOL)


def snake(operation_id: str) -> str:
    """``validateScenario`` -> ``validate_scenario`` (the generator's module name)."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", operation_id).lower()


def operations(doc: dict) -> dict[str, str]:
    """operationId -> ``METHOD path`` of every operation of the document."""
    return {op["operationId"]: f"{method.upper()} {path}" for path, item in doc["paths"].items()
            for method, op in item.items()}


def missing_operations(doc: dict, generated: Path) -> list[str]:
    """The operations with no module defining the four functions under ``generated``/api."""
    modules = {p.stem: p for p in (generated / "api").rglob("*.py")}
    bad = []
    for op_id, where in operations(doc).items():
        path = modules.get(snake(op_id))
        if path is None:
            bad.append(f"{where} ({op_id}): no module")
            continue
        defined = {n.name for n in ast.walk(ast.parse(path.read_text()))
                   if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}
        if FUNCTIONS - defined:
            bad.append(f"{where} ({op_id}): {path.name} lacks {', '.join(sorted(FUNCTIONS - defined))}")
    return bad


def generate(tool: str, openapi: Path, out: Path) -> subprocess.CompletedProcess[str]:
    cmd = [tool, "generate", "--path", str(openapi), "--meta", "none", "--output-path", str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--openapi", type=Path, default=ROOT / "openapi" / "openapi.json")
    ap.add_argument("--tool", default=None)
    args = ap.parse_args(argv)
    tool = find_tool(args.tool)
    if tool is None:
        print(f"{TOOL} not found (--tool, $IMUTWIN_OPENAPI_PYTHON_CLIENT or PATH)", file=sys.stderr)
        return 2
    doc = json.loads(args.openapi.read_text())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "client"
        run = generate(tool, args.openapi, out)
        if run.returncode != 0:
            print(run.stdout, run.stderr, sep="\n", file=sys.stderr)
            return 1
        bad = missing_operations(doc, out)
    for line in bad:
        print(line, file=sys.stderr)
    print(f"{len(operations(doc)) - len(bad)} of {len(operations(doc))} operations generated")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
