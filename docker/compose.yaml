# The HIT–Purdue split as three containers, each with its own address:
#
#   docker/build                               # the image and the run's certificates
#   docker-compose -f docker/compose.yaml up   # one run: summary, comparisons
#
# numerical (10.78.0.10) ── wan ── physical (10.78.0.20 | 10.79.0.20) ── lab ── target (10.79.0.30)
#
# The numerical site is not on the lab network, so it cannot reach the
# target. The log, the summary and the report go to out/docker on the host
# (the physical site's process logs to out/docker/physical, the target's
# record to out/docker/target.csv). Settings (environment):
#   RTHS_RUN       run id (default docker; a run replaces an earlier run's files of the same id)
#   RTHS_MODE      lockstep (default) or realtime; the target is stepped or free-running to match
#   RTHS_DURATION  run length [s] (default 10)
#   RTHS_LAUNCH    the launch file in the containers (default the image's docker/deployment.toml)
#   RTHS_OUT, RTHS_CERTS  host folders mounted at /out and /certs
#   RTHS_WAN, RTHS_LAB    the networks' first three octets, with a launch file to match
#   RTHS_IMAGE     the image (default rths:0.1.0, what docker/build tags)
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
    - ${RTHS_OUT:-../out/docker}:/out
    - ${RTHS_CERTS:-./certs}:/certs:ro

services:
  numerical:
    <<: *site
    command: ["launch", "${RTHS_LAUNCH:-/rths/docker/deployment.toml}", "--site", "numerical",
              "--run", "${RTHS_RUN:-docker}", "--mode", "${RTHS_MODE:-lockstep}",
              "--duration", "${RTHS_DURATION:-10}", "--out", "/out"]
    networks:
      wan:
        ipv4_address: ${RTHS_WAN:-10.78.0}.10

  physical:
    <<: *site
    command: ["launch", "${RTHS_LAUNCH:-/rths/docker/deployment.toml}", "--site", "physical",
              "--run", "${RTHS_RUN:-docker}", "--mode", "${RTHS_MODE:-lockstep}",
              "--duration", "${RTHS_DURATION:-10}", "--out", "/out/physical"]
    networks:
      wan:
        ipv4_address: ${RTHS_WAN:-10.78.0}.20
      lab:
        ipv4_address: ${RTHS_LAB:-10.79.0}.20

  # The lab's real-time target (the emulator): it needs no certificate, it
  # speaks UDP datagrams to the plant only.
  target:
    <<: *run
    volumes:
      - ${RTHS_OUT:-../out/docker}:/out
    command: ["target", "${RTHS_LAUNCH:-/rths/docker/deployment.toml}", "--mode", "${RTHS_MODE:-lockstep}",
              "--once", "--record", "/out/target.csv"]
    networks:
      lab:
        ipv4_address: ${RTHS_LAB:-10.79.0}.30

networks:
  wan:
    ipam:
      config:
        - subnet: ${RTHS_WAN:-10.78.0}.0/24
  lab:
    internal: true
    ipam:
      config:
        - subnet: ${RTHS_LAB:-10.79.0}.0/24
