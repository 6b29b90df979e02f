# The shard map of docker/compose.sharded.yaml: two memory services behind nginx. Both files
# are written from it (docs/sharding.md):
#   scorecard shards nginx-config docker/shards.yaml > docker/nginx.sharded.conf
#   scorecard shards compose docker/shards.yaml -o docker/compose.sharded.yaml
# Addresses are compose service names; each shard's volume is mounted at its data_dir. The
# keys come from the compose secret (docker/keys.yaml), so this map names no keys_file.
proxy:
  listen: 0.0.0.0:8750
  access_log: true
shards:
  - name: shard-0
    address: memory-0:8750
    data_dir: /data
  - name: shard-1
    address: memory-1:8750
    data_dir: /data
