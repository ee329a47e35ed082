import { defineConfig } from "vite";

// `npm run dev` proxies the API and the WebSocket to a gateway on :8000; `npm run build` writes
// dist/, which the gateway serves at /.
export default defineConfig({
  server: {
    proxy: {
      "/api": "http://127.0.0.1:8000",
      "/ws": { target: "ws://127.0.0.1:8000", ws: true },
    },
  },
  build: { outDir: "dist", sourcemap: true, chunkSizeWarningLimit: 1000 }, // three.js is most of it
});
