#!/bin/bash
# The fleet across two "hosts" inside the sandbox (BENCHMARKS.md, "A fleet"): two network
# namespaces joined by a veth pair, the learner in one (10.77.0.1), the robots in the other
# (10.77.0.2), every node with `--network` set to its address and DDS Security enforced.
# Needs root (ip netns) and binaries built with the security feature:
#   cargo build --release -p egtqc_cli -p egtqc_node -p sim_bridge \
#       --features egtqc_cli/security,egtqc_node/security,sim_bridge/security
#   docs/fleet/two-hosts.sh OUT [ROBOTS] [SECONDS]
# Writes OUT/keystore, OUT/learner.log (its summary is the line with "egtqc_learner"),
# OUT/robots.log and OUT/bags/robotk/.
set -eu
out=$(realpath -m "$1"); robots=${2:-2}; secs=${3:-60}
B=$(realpath "${EGTQC:-target/release}")
here=$(realpath "$(dirname "$0")/../../launch_configs")
ckpt=$(realpath "$(dirname "$0")/../../zoo/fetch-reach/checkpoint")
A=egtqc-learner-host; R=egtqc-robot-host
cleanup() { ip netns del "$A" 2>/dev/null || true; ip netns del "$R" 2>/dev/null || true; }
trap cleanup EXIT
cleanup
rm -rf "$out"; mkdir -p "$out"
# The keystore: one enclave per node (fully qualified names).
ks="$out/keystore"
"$B/egtqc" security keystore create "$ks" > /dev/null
enclaves=(/egtqc_learner)
for ((k = 0; k < robots; k++)); do enclaves+=("/robot$k/sim_bridge" "/robot$k/egtqc_policy"); done
for e in "${enclaves[@]}"; do "$B/egtqc" security enclave create "$ks" "$e" > /dev/null; done
# Two hosts on one wire.
ip netns add "$A"; ip netns add "$R"
ip link add egtqc-va type veth peer name egtqc-vr
ip link set egtqc-va netns "$A"; ip link set egtqc-vr netns "$R"
ip -n "$A" addr add 10.77.0.1/24 dev egtqc-va; ip -n "$R" addr add 10.77.0.2/24 dev egtqc-vr
for ns in "$A" "$R"; do
  ip -n "$ns" link set lo up
  dev=$([ "$ns" = "$A" ] && echo egtqc-va || echo egtqc-vr)
  ip -n "$ns" link set "$dev" up
  ip -n "$ns" route add 224.0.0.0/4 dev "$dev"   # DDS discovery is multicast
done
# SECURITY=off runs the same without DDS Security (to tell its part from the network's).
if [ "${SECURITY:-on}" = on ]; then
  export ROS_SECURITY_ENABLE=true ROS_SECURITY_KEYSTORE="$ks" ROS_SECURITY_STRATEGY=Enforce
fi
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-184}
ip netns exec "$A" "$B/egtqc_learner" --checkpoint "$ckpt" --network 10.77.0.1 \
  --duration $((secs + 10)) > "$out/learner.log" 2>&1 &
learner=$!
sleep 2
ip netns exec "$R" "$B/egtqc" launch "$here/fleet.launch.yaml" robots:="$robots" learner:=false \
  network:=10.77.0.2 checkpoint:="$ckpt" duration:="$secs" record:="$out/bags" \
  > "$out/robots.log" 2>&1
wait "$learner"
grep '"node":"egtqc_learner"' "$out/learner.log" | tail -n 1
