import subprocess
import sys

import gantry_core


def test_importing_gantry_core_pulls_in_no_server_code():
    code = (
        "import sys, gantry_core, gantry_core.twin\n"
        "bad = [m for m in ('fastapi', 'starlette', 'uvicorn', 'asyncio', 'backend', 'sqlite3', 'httpx') if m in sys.modules]\n"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_public_api_is_curated_and_sorted():
    names = gantry_core.__all__
    # ruff's RUF022 order: CONSTANTS, then Classes, then functions, each alphabetical
    assert names == sorted(names, key=lambda n: (0 if n.isupper() else 1 if n[0].isupper() else 2, n))
    for name in names:
        obj = getattr(gantry_core, name)
        if callable(obj) and not isinstance(obj, type):
            assert obj.__doc__ and "Examples" in obj.__doc__, f"{name} needs a numpydoc docstring with an example"
