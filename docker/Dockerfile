# The rths image: the statically linked binary, the configs and launch files
# and nothing else (no base image, no shell). docker/build assembles the
# root file system as rootfs.tar (one layer, keeping the binary's file
# capability) and builds it as rths:<version>. The containers run as an
# unprivileged user: this default, or the compose files' RTHS_UID:RTHS_GID.
FROM scratch
ADD rootfs.tar /
WORKDIR /rths
USER 65532:65532
ENTRYPOINT ["/rths/bin/rths"]
CMD ["--help"]
