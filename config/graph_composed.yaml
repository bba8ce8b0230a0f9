# The workcell graph with the loop's kinematics and controller composed in one process (one
# executor; pam_pogo_control container): `pam-pogo up --graph graph_composed.yaml`, or
# `pam-pogo protocol --graph graph_composed.yaml`. Everything else is graph.yaml's.
# Nodes with the same `process` name share a process; their names, parameters, topics,
# services and lifecycles are unchanged. Why and what it saves: docs/ARCHITECTURE.md,
# "Composition".
extends: graph.yaml
nodes:
  kinematics:
    process: loop
  controller:
    process: loop
