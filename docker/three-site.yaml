# Multi-site hybrid simulation as five containers (docker/three-site.toml):
# the numerical site and two labs, each lab with its own target emulator
# on its own lab network.
#
#   docker/build                                  # the image and the certificates
#   docker-compose -f docker/three-site.yaml up   # one run: summary, comparison
#
# The log and the summary go to out/docker-three-site on the host (each
# lab's process logs under it, each target's record beside). Settings
# (environment), as docker/compose.yaml's:
#   RTHS_RUN, RTHS_MODE, RTHS_DURATION, RTHS_IMAGE
#   RTHS_LAUNCH    the deployment in the containers (default the image's docker/three-site.toml)
#   RTHS_OUT, RTHS_CERTS  host folders mounted at /out and /certs
#   RTHS_WAN, RTHS_LAB, RTHS_LAB2  the networks' first three octets, with a launch file to match
version: "2.4"

# Every container runs as the invoking user (docker/build writes docker/.env)
# and may run its loops SCHED_FIFO (realtime_priority): CAP_SYS_NICE, which
# the image's binary takes up though unprivileged (its file capability), and
# the kernel's realtime budget where it groups it (cgroup v1 with
# cpu.rt_runtime_us: RTHS_CPU_RT_RUNTIME per container, e.g. 300ms, out of dockerd's
# --cpu-rt-runtime). RTHS_RTPRIO sets an rtprio limit instead of the
# capability, where the engine may raise it. docs/deployment.md explains.
x-run: &run
  image: ${RTHS_IMAGE:-rths:0.1.0}
  user: "${RTHS_UID:-65532}:${RTHS_GID:-65532}"
  cap_add: [SYS_NICE]
  cpu_rt_runtime: ${RTHS_CPU_RT_RUNTIME:-0us}
  ulimits:
    rtprio: ${RTHS_RTPRIO:-0}

x-site: &site
  <<: *run
  volumes:
    - ${RTHS_OUT:-../out/docker-three-site}:/out
    - ${RTHS_CERTS:-./certs-three-site}:/certs:ro

services:
  numerical:
    <<: *site
    command: ["launch", "${RTHS_LAUNCH:-/rths/docker/three-site.toml}", "--site", "numerical",
              "--run", "${RTHS_RUN:-docker-three-site}", "--mode", "${RTHS_MODE:-lockstep}",
              "--duration", "${RTHS_DURATION:-10}", "--out", "/out"]
    networks:
      wan:
        ipv4_address: ${RTHS_WAN:-10.78.0}.10

  lab1:
    <<: *site
    command: ["launch", "${RTHS_LAUNCH:-/rths/docker/three-site.toml}", "--site", "lab1",
              "--run", "${RTHS_RUN:-docker-three-site}", "--mode", "${RTHS_MODE:-lockstep}",
              "--duration", "${RTHS_DURATION:-10}", "--out", "/out/lab1"]
    networks:
      wan:
        ipv4_address: ${RTHS_WAN:-10.78.0}.21
      lab1:
        ipv4_address: ${RTHS_LAB:-10.79.0}.21

  lab2:
    <<: *site
    command: ["launch", "${RTHS_LAUNCH:-/rths/docker/three-site.toml}", "--site", "lab2",
              "--run", "${RTHS_RUN:-docker-three-site}", "--mode", "${RTHS_MODE:-lockstep}",
              "--duration", "${RTHS_DURATION:-10}", "--out", "/out/lab2"]
    networks:
      wan:
        ipv4_address: ${RTHS_WAN:-10.78.0}.22
      lab2:
        ipv4_address: ${RTHS_LAB2:-10.80.0}.22

  # Each lab's real-time target (the emulator), reachable from its lab only.
  target1:
    <<: *run
    volumes:
      - ${RTHS_OUT:-../out/docker-three-site}:/out
    command: ["target", "${RTHS_LAUNCH:-/rths/docker/three-site.toml}", "--node", "plant-lab1",
              "--mode", "${RTHS_MODE:-lockstep}", "--once", "--record", "/out/target1.csv"]
    networks:
      lab1:
        ipv4_address: ${RTHS_LAB:-10.79.0}.31

  target2:
    <<: *run
    volumes:
      - ${RTHS_OUT:-../out/docker-three-site}:/out
    command: ["target", "${RTHS_LAUNCH:-/rths/docker/three-site.toml}", "--node", "plant-lab2",
              "--mode", "${RTHS_MODE:-lockstep}", "--once", "--record", "/out/target2.csv"]
    networks:
      lab2:
        ipv4_address: ${RTHS_LAB2:-10.80.0}.32

networks:
  wan:
    ipam:
      config:
        - subnet: ${RTHS_WAN:-10.78.0}.0/24
  lab1:
    internal: true
    ipam:
      config:
        - subnet: ${RTHS_LAB:-10.79.0}.0/24
  lab2:
    internal: true
    ipam:
      config:
        - subnet: ${RTHS_LAB2:-10.80.0}.0/24
