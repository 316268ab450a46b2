"""pa10-servo server: simulation, run service, live view."""

from server.sim.gl import select_gl_backend

# Chosen at import time so that every `import server...` sets MUJOCO_GL before mujoco loads.
select_gl_backend()
