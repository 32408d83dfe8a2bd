# Scenario S1 (3 robots) as one container per process: the coordinator serves the map and the
# claims, the sim owns the world, and each robot's agent runs its own MPC. Zenoh peers with
# explicit endpoints: everyone connects to the coordinator, the agents to the sim as well (a
# configured link is re-opened after a partition; one found by gossip not always), and each
# process listens on its own container address (multicast scouting is off in claimnav; it
# would not cross the bridge network).
#
# Secure by default (docs/security.md): every link is mutual TLS, and every process enforces the
# fleet's access control. Each container gets only its own key and certificate, the CA's
# certificate and fleet.json, read-only. Make them first, keeping ca.key away from the fleet:
#   claimnav certs --out CERTS --fleet compose --robots 3
# Build the image (deploy/build-image.sh), then:
#   CLAIMNAV_CERTS=CERTS docker-compose -f deploy/docker-compose.yml up
# deploy/compose-test.sh does all of it. For more robots: raise --robots (in certs and the
# coordinator) and add agent services with the next --id and their own certificate.
version: "3.7"

services:
  coordinator:
    image: claimnav:local
    environment:
      # true: decide each robot's report as it comes (the sim's pace, below).
      - CLAIMNAV_REALTIME=${CLAIMNAV_REALTIME:-false}
    command: ["coordinator", "--scenario", "s1", "--robots", "3", "--seed", "1",
              "--listen", "tls/0.0.0.0:7447", "--fleet", "compose", "--tls", "/certs"]
    volumes:
      - "${CLAIMNAV_CERTS:?set CLAIMNAV_CERTS to the directory claimnav certs made}/ca.pem:/certs/ca.pem:ro"
      - ${CLAIMNAV_CERTS}/fleet.json:/certs/fleet.json:ro
      - ${CLAIMNAV_CERTS}/coordinator.pem:/certs/coordinator.pem:ro
      - ${CLAIMNAV_CERTS}/coordinator.key:/certs/coordinator.key:ro
  sim:
    image: claimnav:local
    depends_on: [coordinator]
    environment:
      # true: pace the sim at wall-clock 5 Hz (the partition test needs a run that lasts).
      - CLAIMNAV_REALTIME=${CLAIMNAV_REALTIME:-false}
    command: ["sim", "--connect", "tls/coordinator:7447", "--listen", "tls/0.0.0.0:7447",
              "--fleet", "compose", "--seed", "1", "--json", "--tls", "/certs"]
    volumes:
      - ${CLAIMNAV_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${CLAIMNAV_CERTS}/fleet.json:/certs/fleet.json:ro
      - ${CLAIMNAV_CERTS}/sim.pem:/certs/sim.pem:ro
      - ${CLAIMNAV_CERTS}/sim.key:/certs/sim.key:ro
  agent-0:
    image: claimnav:local
    depends_on: [coordinator]
    command: ["agent", "--id", "0", "--connect", "tls/coordinator:7447",
              "--connect", "tls/sim:7447",
              "--listen", "tls/0.0.0.0:7447", "--fleet", "compose", "--tls", "/certs"]
    volumes:
      - ${CLAIMNAV_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${CLAIMNAV_CERTS}/fleet.json:/certs/fleet.json:ro
      - ${CLAIMNAV_CERTS}/agent-0.pem:/certs/agent-0.pem:ro
      - ${CLAIMNAV_CERTS}/agent-0.key:/certs/agent-0.key:ro
  agent-1:
    image: claimnav:local
    depends_on: [coordinator]
    command: ["agent", "--id", "1", "--connect", "tls/coordinator:7447",
              "--connect", "tls/sim:7447",
              "--listen", "tls/0.0.0.0:7447", "--fleet", "compose", "--tls", "/certs"]
    volumes:
      - ${CLAIMNAV_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${CLAIMNAV_CERTS}/fleet.json:/certs/fleet.json:ro
      - ${CLAIMNAV_CERTS}/agent-1.pem:/certs/agent-1.pem:ro
      - ${CLAIMNAV_CERTS}/agent-1.key:/certs/agent-1.key:ro
  agent-2:
    image: claimnav:local
    depends_on: [coordinator]
    command: ["agent", "--id", "2", "--connect", "tls/coordinator:7447",
              "--connect", "tls/sim:7447",
              "--listen", "tls/0.0.0.0:7447", "--fleet", "compose", "--tls", "/certs"]
    volumes:
      - ${CLAIMNAV_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${CLAIMNAV_CERTS}/fleet.json:/certs/fleet.json:ro
      - ${CLAIMNAV_CERTS}/agent-2.pem:/certs/agent-2.pem:ro
      - ${CLAIMNAV_CERTS}/agent-2.key:/certs/agent-2.key:ro
