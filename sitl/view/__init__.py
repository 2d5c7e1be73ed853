"""`python -m sitl.view`: a live view of every vehicle in the browser, fed by Zenoh (docs/view.md).

- samples: checks a Zenoh sample of schema version 1 (a malformed one is refused, not shown);
- fleet: what the page shows of every vehicle (latest samples, down-sampled history, reference,
  real-time factor, age), updated by Zenoh's threads and read by the server's;
- feed: the Zenoh subscribers and queries that fill the fleet;
- server: the HTTP server: the page's assets (static/) and the Server-Sent Events stream;
- __main__: the command line.
"""
