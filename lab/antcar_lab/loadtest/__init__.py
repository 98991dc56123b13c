"""`antcar loadtest`: how many robots one mushroom service carries, and at what latency.

- `views`: real optic-lobe thumbnails, rendered once up front;
- `robot`: the Locust user class, one simulated robot over Zenoh (the locustfile);
- `ledger`: one robot's views sent, answered (latency) and dropped;
- `hosts`, `netns`, `docker_hosts`: where the router, the mushroom services and the load
  generators run: local processes, network-namespace hosts, or containers on Docker hosts;
- `run`: one load test (the JSON document); `sweep`: several, with the table, plot and knee;
- `cli`: the command.
"""
