# claimnav's one image: the binary, the C libraries it links and the scenario maps, nothing
# else. Built FROM scratch by deploy/build-image.sh from a root filesystem assembled here, so no
# base image is pulled.
FROM scratch
COPY . /
ENV CLAIMNAV_SCENARIOS=/scenarios
ENTRYPOINT ["/claimnav"]
