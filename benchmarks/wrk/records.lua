-- POST request bodies for wrk from a file of records, taken in turn; unlike
-- bodies.lua a body may hold any bytes (the v2 binary tensor data extension).
-- Each record: a line "HEADER_LENGTH BODY_LENGTH CONTENT_TYPE", then BODY_LENGTH
-- bytes. HEADER_LENGTH > 0 sends it as Inference-Header-Content-Length (the JSON
-- header's size; the raw tensor bytes follow it). Usage:
--   wrk -s benchmarks/wrk/records.lua URL -- RECORDS_FILE
-- done() prints the same "WRK_JSON " line as bodies.lua.

local requests = {}
local next_request = 1

function init(args)
  local path = args[1]
  local file = assert(io.open(path, "rb"), "cannot open records file " .. tostring(path))
  while true do
    local line = file:read("*l")
    if line == nil or #line == 0 then break end
    local header_length, body_length, content_type = line:match("^(%d+) (%d+) (%S+)$")
    assert(header_length, "bad record line in " .. path .. ": " .. line)
    local body = file:read(tonumber(body_length))
    local headers = {["Content-Type"] = content_type}
    if tonumber(header_length) > 0 then
      headers["Inference-Header-Content-Length"] = header_length
    end
    requests[#requests + 1] = wrk.format("POST", nil, headers, body)
  end
  file:close()
  assert(#requests > 0, "no records in " .. path)
  next_request = math.random(#requests)
end

function request()
  local r = requests[next_request]
  next_request = next_request % #requests + 1
  return r
end

function done(summary, latency, requests)
  local e = summary.errors
  io.write(string.format(
    'WRK_JSON {"requests": %d, "duration_us": %d, "bytes": %d, ' ..
    '"errors": {"connect": %d, "read": %d, "write": %d, "status": %d, "timeout": %d}, ' ..
    '"latency_us": {"p50": %d, "p90": %d, "p99": %d, "max": %d, "mean": %.1f}}\n',
    summary.requests, summary.duration, summary.bytes,
    e.connect, e.read, e.write, e.status, e.timeout,
    latency:percentile(50), latency:percentile(90), latency:percentile(99),
    latency.max, latency.mean))
end
