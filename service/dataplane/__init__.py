"""The transport-neutral data plane: what every request costs, who makes it, and whether
it may run now — shared by REST, the WebSocket and gRPC, which only translate.

``limits``     the cost limits of one request (keyframes, nodes, edges, work budget)
``admission``  requests in progress at once, shed past a bound
``callers``    who a request comes from (API key or peer address) and their quotas
``parsing``    JSON with a nesting limit, for bodies and messages alike

Nothing here imports a web framework; every refusal is a :mod:`service.failures`
error naming the setting that refused it.
"""
