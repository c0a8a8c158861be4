# Real-time priority for the loops in their containers (see compose.yaml): with compose.yaml,
#
#   docker-compose -f compose.yaml -f compose.realtime.yaml up --build --abort-on-container-exit --exit-code-from conductor
#
# (scripts/compose-smoke.sh --realtime). A non-root process may take SCHED_FIFO up to its rtprio
# limit; SYS_NICE lets a process raise its Zenoh threads one priority above its loop. The Docker
# daemon must be allowed to raise that limit (CAP_SYS_RESOURCE), or the containers do not start
# ("error setting rlimit type 14").
version: "2.4"

x-realtime: &realtime
  cap_add: [SYS_NICE]
  ulimits:
    rtprio: 99

services:
  router: *realtime
  master: *realtime
  slave: *realtime
  operator: *realtime
  conductor: *realtime
