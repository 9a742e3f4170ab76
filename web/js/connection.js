// The WebSocket to /ws: connect, reconnect with backoff, dispatch the server's messages,
// and the operator lease (auth, take over, lease lost).

import * as F from "./fields.js";
import { state, setConnected, nextRetryDelay } from "./state.js";

function wsUrl() {
  const p = location.protocol === "https:" ? "wss:" : "ws:";
  return `${p}//${location.host}/ws`;
}

/**
 * The connection. `on` receives what happens:
 * - conn(c): "connecting", "open" or "closed";
 * - beforeReconnect(): a promise run before each reconnection attempt (reload the design);
 * - hello(m), telemetry(m): those messages;
 * - granted(): this page holds the operator lease;
 * - refused(): an auth was refused (the reason follows as an error: bad_token, lease_held,
 *   ...; what the page says comes from that code, not from the refusal);
 * - leaseLost(message): another operator took the lease from this page;
 * - stopped(by): a stop with the token was honoured;
 * - serverError(code, message): every error, with the server's own code;
 * - closed(): the connection ended (the page is an observer now).
 */
export function createConnection(on) {
  let ws = null;

  function connect() {
    on.conn("connecting");
    let sock;
    try {
      sock = new WebSocket(wsUrl());
    } catch (e) {
      scheduleReconnect();
      return;
    }
    ws = sock;
    sock.onopen = () => {
      setConnected(true);
      on.conn("open");
    };
    sock.onmessage = (ev) => {
      let m;
      try {
        m = JSON.parse(ev.data);
      } catch (e) {
        return;
      }
      dispatch(m);
    };
    sock.onclose = () => {
      setConnected(false);
      if (ws === sock) ws = null;
      on.closed();
      on.conn("closed");
      scheduleReconnect();
    };
    sock.onerror = () => {};
  }

  function scheduleReconnect() {
    setTimeout(() => {
      on.beforeReconnect().finally(connect);
    }, nextRetryDelay());
  }

  function send(obj) {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
  }

  function dispatch(m) {
    switch (F.messageType(m)) {
      case "hello":
        on.hello(m);
        break;
      case "auth":
        if (F.auth.ok(m) && F.auth.role(m) === "operator") on.granted();
        else on.refused();
        break;
      case "lease_lost":
        on.leaseLost(F.leaseLost.message(m));
        break;
      case "error": {
        const code = F.wsError.code(m);
        if (code === "lease_lost") on.leaseLost(F.wsError.message(m));
        else on.serverError(code, F.wsError.message(m));
        break;
      }
      case "stopped":
        on.stopped(F.stopped.by(m));
        break;
      case "handover":
        // The lease went to ROS 2 (telemetry's lease says so too): this page observes now.
        on.handedOver();
        break;
      case "telemetry":
        on.telemetry(m);
        break;
      default:
        break;
    }
  }

  return {
    connect,
    send,
    /** Ask for the operator lease with the token; `takeOver` displaces the holder. */
    authenticate(token, takeOver) {
      send({ type: "auth", token, take_over: takeOver });
    },
    /** Stop: the operator's own (no token), or anyone's with the token. */
    stop(token) {
      send(token ? { type: "stop", token } : { type: "stop" });
    },
    /** Hand the lease to the ROS 2 node's command topics (the controller holds). */
    handover() {
      send({ type: "handover", to: "ros2" });
    },
    /** Give up the lease: close the connection (the server holds; the page reconnects). */
    release() {
      if (ws) ws.close();
    },
    get connected() {
      return state.connected;
    },
  };
}
