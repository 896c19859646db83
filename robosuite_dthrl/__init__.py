"""robosuite (MuJoCo) backend of DT-HRL: not implemented yet (see the robosuite backend issue).
``policies.controller.BACKENDS["robosuite"]`` points here once it exists."""
