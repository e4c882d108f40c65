import sys; sys.path.insert(0, "/tmp/exp")
import wbqp_jax; assert wbqp_jax.__file__.startswith("/tmp/exp"), wbqp_jax.__file__
src = open("stall.py").read()
head, tail = src.split("for v in [1e-12]:")
exec(head)
body_probs = """
for R in (1.0, 100.0, 10.0):
    ipm.STAGE = R
    out = []
    for k, (qp, cfg) in probs.items():
        s = wb.solve_qp(qp, solver=cfg)
        out.append(f"{k}:{int(s.status)}/{int(s.iterations)}")
    print(R, " ".join(out), flush=True)
"""
exec(body_probs)
exec(open('ant.py').read().split('for mi')[0])
import dataclasses
stack = dataclasses.replace(stack, orthogonal_pins=False)
for R in (1.0, 100.0, 10.0):
    ipm.STAGE = R
    s = wb.solve_hierarchy(stack, terms, tasks)
    print(R, "hier", s.status, s.iterations)
