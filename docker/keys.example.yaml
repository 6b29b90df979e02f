# Copy to docker/keys.yaml and replace the keys. A key may be given as sha256:<hex digest>.
keys:
  - {name: robot-fleet, role: agent, key: change-me-agent}
  - {name: curator-1, role: curator, key: change-me-curator}
  - {name: ops, role: admin, key: change-me-admin}
