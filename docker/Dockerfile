# The rths image: the statically linked binary, the configs and launch files
# and nothing else (no base image, no shell). docker/build assembles the
# context and builds it as rths:<version>.
FROM scratch
COPY tmp /tmp
COPY rths /rths/bin/rths
COPY configs /rths/configs
COPY launch /rths/launch
COPY docker /rths/docker
WORKDIR /rths
ENTRYPOINT ["/rths/bin/rths"]
CMD ["--help"]
