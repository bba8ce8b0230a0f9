"""Resolve requirements.in into requirements.lock (name==version of every distribution pip installs).

`pip freeze` is not usable for this: the ROS wheels bundle many sub-distributions (action_msgs,
rclpy, ...) that are not on any index, so a frozen list cannot be installed again.
"""
import json
import subprocess
import sys
import tempfile
from pathlib import Path

root = Path(__file__).resolve().parents[1]
with tempfile.TemporaryDirectory() as tmp:
    report = Path(tmp) / 'report.json'
    subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet', '--dry-run',
                    '--ignore-installed', '--report', str(report), '-r',
                    str(root / 'requirements.in')], check=True)
    items = sorted((i['metadata']['name'], i['metadata']['version'])
                   for i in json.loads(report.read_text())['install'])
lines = ['# Pinned from requirements.in by `make lock` (pip resolver report, every real '
         'distribution); install with pip -r.'] + [f'{n}=={v}' for n, v in items]
(root / 'requirements.lock').write_text('\n'.join(lines) + '\n')
print(f'requirements.lock: {len(items)} pinned distributions')
