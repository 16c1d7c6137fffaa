"""`grader bench [--quick] [--corpus DIR] [--out docs/]`: what grading accuracy costs in time, and the speed floors.

Grading accuracy is how far the score a submission gets with some settings is from the score it gets at
ground-truth settings. The benchmark grades a fixed corpus (correct submissions and every known mistake of
several assignments, read from the folder ``--corpus`` names, by default ``tests/students`` of a source checkout)
while sweeping one setting at a time from the defaults:

* image size: the longer side scaled to 64 .. 1024 px (the scene's own size is the default);
* samples per pixel: 1, 4 (MSAA), 16 (4x MSAA on 2x2 supersampling: llvmpipe's MSAA stops at 4);
* mesh tessellation: sphere stacks/slices, pawn, torus, plane and cube tessellation scaled 0.5 .. 8;
* framebuffer precision: float32 or 8-bit (an RGBA8 colour attachment, read back as k / 255);
* comparator: plain per-pixel error, the 3x3 edge-tolerant error (the engine's), FLIP -- each turned into the
  fraction of pixels over the tolerance and scored with the engine's formula (FLIP's tolerance: the FLIP value
  of the assignment's threshold as a uniform step on mid-grey).

For each point: the time to grade the corpus on a warm renderer (reference and variant renders cached, as a
long-lived worker has them; median and spread of several runs; every run compiles fresh sources, so the
driver's shader cache cannot help), and the per-scene score error against two ground truths, max and mean over
the corpus, with how many pass/fail verdicts (full marks or not) and diagnoses differ:

* ``GT``: the highest setting of every axis (1024 px, 16 samples, finest mesh, float32, edge-tolerant); for
  scenes of smooth spheres shaded per fragment the reference is the analytic ray cast of grader.engine.oracle (one
  sample at each pixel centre, so the student is rendered with one sample there too);
* ``GT-mesh``: the same on the scenes' own meshes. A scene's mesh is part of the exercise (coarse meshes are
  what make a missing renormalisation or Gouraud-instead-of-Phong visible), so the Pareto front and the choice
  of defaults use this one; the tessellation rows' error against ``GT`` shows how far the exercise moves from the
  smooth limit.

The sweep grades through the engine's own steps (compile, render, the worker cache's references, the closest
reference, score, diagnosis) without PNGs, FLIP maps or model matching; at the defaults its scores and
diagnoses are checked to equal grade_job's. In the same run: the float64 oracle against the GPU reference
(time, difference), effect-specialised against all-effects reference programs, the share of a grading run
spent in each stage (grader.core.timing), and the speed floors, all as ratios measured now. Writes ``bench.md``,
``bench.png`` and ``bench.json`` into the output folder.

Modules: ``settings`` (the sweep's points, scenes at a point), ``corpus`` (the submissions, read from the corpus
folder), ``sweep`` (grading the corpus at a point, errors against a ground truth, the Pareto front), ``extras``
(oracle, specialisation, stage shares, FLIP on demand), ``jobs`` (what the floors run in sandbox workers, at a
stable module path: workers import them by name), ``floors`` (the speed floors), ``plot`` and ``report`` (the
outputs), ``run`` (the orchestration `grader bench` calls).
"""
