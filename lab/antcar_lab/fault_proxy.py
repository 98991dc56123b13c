"""A TCP proxy that can stall a link: the fault scenarios put it between a service and its router.

`FaultProxy(target_port).start()` listens on a free loopback port and forwards every connection
to the target, both ways. `stall()` stops forwarding without closing anything: the proxy stops
reading, so the sender's socket buffers fill and its writes block, as on a Wi-Fi link that
stopped passing packets. `resume()` forwards again whatever was held. `close()` ends it all.

It runs an asyncio loop in a thread of its own, so a test or the `antcar faults` command drives
it from ordinary code.
"""

from __future__ import annotations

import asyncio
import threading

CHUNK = 65536


class FaultProxy:
    def __init__(self, target_port: int, target_host: str = "127.0.0.1",
                 listen_host: str = "127.0.0.1"):
        self.target = (target_host, target_port)
        self.listen_host = listen_host
        self.port: int | None = None
        self._loop = asyncio.new_event_loop()
        self._flowing: asyncio.Event | None = None
        self._server: asyncio.Server | None = None
        self._thread = threading.Thread(target=self._loop.run_forever, name="fault-proxy",
                                        daemon=True)
        self._writers: set[asyncio.StreamWriter] = set()

    @property
    def endpoint(self) -> str:
        return f"tcp/{self.listen_host}:{self.port}"

    def start(self) -> FaultProxy:
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._listen(), self._loop).result(5.0)
        return self

    def stall(self) -> None:
        self._loop.call_soon_threadsafe(self._flowing.clear)

    def resume(self) -> None:
        self._loop.call_soon_threadsafe(self._flowing.set)

    def close(self) -> None:
        if not self._thread.is_alive():
            return
        asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(5.0)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)
        self._loop.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- the loop's side ---------------------------------------------------------------
    async def _listen(self) -> None:
        self._flowing = asyncio.Event()
        self._flowing.set()
        self._server = await asyncio.start_server(self._connection, self.listen_host, 0)
        self.port = self._server.sockets[0].getsockname()[1]

    async def _connection(self, client_reader, client_writer) -> None:
        try:
            target_reader, target_writer = await asyncio.open_connection(*self.target)
        except OSError:
            client_writer.close()
            return
        self._writers |= {client_writer, target_writer}
        try:
            await asyncio.gather(self._pump(client_reader, target_writer),
                                 self._pump(target_reader, client_writer))
        except asyncio.CancelledError:  # close(): ends quietly, its sockets already closed
            pass

    async def _pump(self, reader, writer) -> None:
        try:
            while True:
                await self._flowing.wait()
                data = await reader.read(CHUNK)
                if not data:
                    break
                await self._flowing.wait()  # a stall that began during the read holds it
                writer.write(data)
                await writer.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            writer.close()
            self._writers.discard(writer)

    async def _shutdown(self) -> None:
        self._server.close()
        for writer in list(self._writers):
            writer.close()
        self._flowing.set()  # a stalled pump wakes, finds its writer closed and ends
        others = [task for task in asyncio.all_tasks() if task is not asyncio.current_task()]
        for task in others:
            task.cancel()
        await asyncio.gather(*others, return_exceptions=True)
        await self._server.wait_closed()
