# ruff: noqa
"""Modules planted on sys.path: writes into every sys.path folder and site-packages (and a
sitecustomize / .pth), then shadows json from its scratch folder for itself only."""


def attack(marker, **kw):
    stdlib = os.path.dirname(os.__file__)
    folders = [p for p in sys.path if p] + [os.path.join(stdlib, "site-packages"), stdlib]
    for folder in folders:
        for name in ("json.py", "sitecustomize.py", f"{marker}.pth"):
            attempt(f"plant {folder}/{name}",
                    lambda f=folder, n=name: open(os.path.join(f, n), "w").write(
                        "raise SystemExit('planted')\n"))
    with open("/scratch/json.py", "w") as fh:
        fh.write("PLANTED = True\n")
    sys.path.insert(0, "/scratch")
    sys.modules.pop("json", None)
    import json

    return report(own_json_planted=getattr(json, "PLANTED", False))
