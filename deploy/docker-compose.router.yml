# Scenario S1 (3 robots) over two networks joined only through a Zenoh router: the robots of a
# fleet spread over Wi-Fi. `site-a` holds the coordinator, the sim and agent 0; `site-b`
# holds agents 1 and 2; the router (the real zenohd, from crates.io, in the same image) is on
# both. Every claimnav process is a Zenoh client of the router: it listens nowhere, and its one
# link is to the router, which routes every message between the sites.
#
# Plain TCP: a secure fleet (docs/security.md) is a mesh of peers, since its access control
# tells senders apart by the certificate of the link a message arrives on, and through a router
# every message arrives on the router's link.
#
# Build the image with zenohd in it (deploy/build-image.sh, with zenohd on the PATH or at
# $CLAIMNAV_ZENOHD: `cargo install zenohd --version 1.10.2 --locked`), then:
#   docker-compose -f deploy/docker-compose.router.yml up
# deploy/compose-test.sh runs it, and cuts site-b off the router mid-run.
version: "3.7"

networks:
  site-a:
  site-b:

x-client: &client
  image: claimnav:local
  depends_on: [router]
  environment:
    - CLAIMNAV_ZENOH_MODE=client
    # true: wall-clock pace (the partition test needs a run that lasts); the coordinator then
    # decides each robot's report as it comes.
    - CLAIMNAV_REALTIME=${CLAIMNAV_REALTIME:-false}
    - CLAIMNAV_FLEET=compose

services:
  router:
    image: claimnav:local
    entrypoint: ["/zenohd"]
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    networks: [site-a, site-b]
  coordinator:
    <<: *client
    command: ["coordinator", "--scenario", "s1", "--robots", "3", "--seed", "1",
              "--connect", "tcp/router:7447"]
    networks: [site-a]
  sim:
    <<: *client
    command: ["sim", "--connect", "tcp/router:7447", "--seed", "1", "--json"]
    networks: [site-a]
  agent-0:
    <<: *client
    command: ["agent", "--id", "0", "--connect", "tcp/router:7447"]
    networks: [site-a]
  agent-1:
    <<: *client
    command: ["agent", "--id", "1", "--connect", "tcp/router:7447"]
    networks: [site-b]
  agent-2:
    <<: *client
    command: ["agent", "--id", "2", "--connect", "tcp/router:7447"]
    networks: [site-b]
