# Scenario S1 (3 robots) as one container per process: the coordinator serves the map and the
# claims, the sim owns the world, and each robot's agent runs its own MPC. Zenoh peers with
# explicit endpoints: everyone connects to the coordinator, the agents to the sim as well (a
# configured link is re-opened after a partition; one found by gossip not always), and each
# process listens on its own container
# address (multicast scouting is off in claimnav; it would not cross the bridge network).
# Build the image first: deploy/build-image.sh. Run: docker-compose -f deploy/docker-compose.yml up
# For more robots: raise --robots and add agent services with the next --id.
version: "3.7"

x-agent: &agent
  image: claimnav:local
  depends_on: [coordinator]

services:
  coordinator:
    image: claimnav:local
    command: ["coordinator", "--scenario", "s1", "--robots", "3", "--seed", "1",
              "--listen", "tcp/0.0.0.0:7447", "--fleet", "compose"]
  sim:
    image: claimnav:local
    depends_on: [coordinator]
    environment:
      # true: pace the sim at wall-clock 5 Hz (the partition test needs a run that lasts).
      - CLAIMNAV_REALTIME=${CLAIMNAV_REALTIME:-false}
    command: ["sim", "--connect", "tcp/coordinator:7447", "--listen", "tcp/0.0.0.0:7447",
              "--fleet", "compose", "--seed", "1", "--json"]
  agent-0:
    <<: *agent
    command: ["agent", "--id", "0", "--connect", "tcp/coordinator:7447",
              "--connect", "tcp/sim:7447",
              "--listen", "tcp/0.0.0.0:7447", "--fleet", "compose"]
  agent-1:
    <<: *agent
    command: ["agent", "--id", "1", "--connect", "tcp/coordinator:7447",
              "--connect", "tcp/sim:7447",
              "--listen", "tcp/0.0.0.0:7447", "--fleet", "compose"]
  agent-2:
    <<: *agent
    command: ["agent", "--id", "2", "--connect", "tcp/coordinator:7447",
              "--connect", "tcp/sim:7447",
              "--listen", "tcp/0.0.0.0:7447", "--fleet", "compose"]
