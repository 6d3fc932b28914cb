"""What `fri run` imports before its workers start, and what a worker imports before its first
trial: checking a protocol needs neither MuJoCo nor the analysis, and the workers' module brings
neither the store's analysis nor nilearn (both would delay the pool's start by seconds)."""
import subprocess
import sys

CHECK = """
import sys
from fri_app.service import protocol
protocol.load("quick")
import fri_app.service.runs.executors, fri_app.service.runs.worker
heavy = {"mujoco", "OpenGL", "nilearn", "pandas", "fri_app.service.analysis", "fri_app.imaging.study"}
print(sorted(heavy & set(sys.modules)))
"""


def test_checking_a_protocol_and_starting_workers_imports_neither_mujoco_nor_the_analysis():
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


ANALYSIS = """
import sys
from fri_app.service import analysis, protocol
from tests.imaging.test_glm import synthetic_trials
from fri_app.imaging import study
analysis.warm(protocol.load("quick"))
result = study.analyse(synthetic_trials(), design={"kind": "block"}, contrasts=["precision - power"], seed=3)
assert result.area_stats["precision - power"]
heavy = {"nilearn.glm", "sklearn", "scipy.stats", "scipy.signal"}
print(sorted(heavy & set(sys.modules)))
"""


def test_a_runs_analysis_imports_neither_nilearns_glm_nor_scipy_stats():
    # ~3 CPU s of imports that a short run waited for after its trials (glm.py, distributions.py)
    out = subprocess.run([sys.executable, "-c", ANALYSIS], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
