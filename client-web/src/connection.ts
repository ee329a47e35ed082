// The live session's WebSocket: binary protobuf both ways, reconnecting by itself (backoff up to
// 2 s) once opened until stopped, and telling the page its state; on every (re)connect the page
// says hello again.
import { ClientBody, decodeServer, encodeClient } from "./codec";
import type { ServerMessage } from "./gen/rendasunder/v1/session_pb";
import { token } from "./api";

export type State = "connecting" | "connected" | "reconnecting" | "closed";

export class Connection {
  private ws: WebSocket | null = null;
  private delay = 100;
  private stopped = false;
  state: State = "connecting";

  constructor(
    private readonly onOpen: () => void,
    private readonly onMessage: (m: ServerMessage) => void,
    private readonly onState: (s: State) => void,
  ) {}

  send(body: ClientBody): void {
    if (this.ws?.readyState === WebSocket.OPEN) this.ws.send(encodeClient(body));
  }

  open(): void {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` +
      (token ? `?token=${encodeURIComponent(token)}` : "");
    const ws = new WebSocket(url);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => {
      this.delay = 100;
      this.setState("connected");
      this.onOpen();
    };
    ws.onmessage = (e) => {
      if (!(e.data instanceof ArrayBuffer)) return;
      try {
        this.onMessage(decodeServer(new Uint8Array(e.data)));
      } catch (err) {
        console.warn("dropped a malformed server message", err);
      }
    };
    ws.onclose = () => {
      this.ws = null;
      if (this.stopped) return this.setState("closed");
      this.setState("reconnecting");
      setTimeout(() => this.open(), this.delay);
      this.delay = Math.min(2000, this.delay * 2);
    };
  }

  // Closes for good: no reconnecting (a watch link whose session has ended).
  stop(): void {
    this.stopped = true;
    this.ws?.close();
  }

  private setState(s: State): void {
    this.state = s;
    this.onState(s);
  }
}
