#!/usr/bin/env python3
"""Peer benchmark of one channel frame with Sionna's TR 38.901 UMa model (PyTorch, Sionna 2.x).

The frame is the one of bhu's `channel_frame/frame_4uav_72x14_8x4` bench (`LinkConfig::default()`):
4 UTs (the UAVs) at [±25, ±25, 50] m, one BS at [-200, 0, 25] m, 3.5 GHz, uplink, BS 2x2
dual-polarised (8 ports, 38.901 pattern), UT 1x2 dual-polarised (4 ports), panels facing each
other, 72 subcarriers x 15 kHz, 14 OFDM symbols (one sample per symbol start, normal CP). Per frame
the model draws the large-scale parameters (`always_generate_lsp=True`, as bhu draws each link's
whole state for a frame) and the rays, and the OFDM frequency response is synthesised in memory
(`cir_to_ofdm_channel`). `--batch B` draws B independent frames per call; the time reported is per
frame (call time / B), best and median of `--repeat` calls after `--warmup` calls.

Sionna's UMa is the terrestrial model (no TR 36.777 aerial extensions), so this is a peer for the
work done per frame, not for the numbers in the channel.

    pip install sionna          # Sionna 2.x, PyTorch CPU/GPU
    python3 reference/sionna_channel_bench.py --batch 1 --batch 10 --json
"""
import argparse
import json
import math
import statistics
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, action="append", help="frames per call (repeatable); default 1 and 10")
    ap.add_argument("--repeat", type=int, default=20, help="timed calls per batch size")
    ap.add_argument("--warmup", type=int, default=3, help="untimed calls first")
    ap.add_argument("--precision", choices=["single", "double"], default="double",
                    help="double = complex128 as bhu (default)")
    ap.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--reuse-lsp", action="store_true",
                    help="draw the large-scale parameters once per topology (Sionna's default), "
                         "rays and synthesis per frame")
    ap.add_argument("--json", action="store_true", help="one JSON line per batch size")
    a = ap.parse_args()

    import torch
    import sionna
    from sionna.phy.channel import cir_to_ofdm_channel, subcarrier_frequencies
    from sionna.phy.channel.tr38901 import UMa, PanelArray

    if a.threads:
        torch.set_num_threads(a.threads)
    fc, k, s, df = 3.5e9, 72, 14, 15e3
    t_sym = (1.0 + 144.0 / 2048.0) / df
    prec, dev = a.precision, a.device
    real = torch.float64 if prec == "double" else torch.float32

    bs_array = PanelArray(num_rows_per_panel=2, num_cols_per_panel=2, polarization="dual",
                          polarization_type="cross", antenna_pattern="38.901",
                          carrier_frequency=fc, precision=prec, device=dev)
    ut_array = PanelArray(num_rows_per_panel=1, num_cols_per_panel=2, polarization="dual",
                          polarization_type="cross", antenna_pattern="38.901",
                          carrier_frequency=fc, precision=prec, device=dev)
    freqs = subcarrier_frequencies(k, df, precision=prec, device=dev)

    bs = [-200.0, 0.0, 25.0]
    uts = [[-25.0, -25.0, 50.0], [25.0, -25.0, 50.0], [25.0, 25.0, 50.0], [-25.0, 25.0, 50.0]]

    def facing(frm, to):
        d = [to[i] - frm[i] for i in range(3)]
        zen = math.atan2(math.hypot(d[0], d[1]), d[2])
        return [math.atan2(d[1], d[0]), zen - math.pi / 2, 0.0]

    centroid = [sum(u[i] for u in uts) / len(uts) for i in range(3)]
    results = []
    for batch in a.batch or [1, 10]:
        model = UMa(carrier_frequency=fc, o2i_model="low", ut_array=ut_array, bs_array=bs_array,
                    direction="uplink", always_generate_lsp=not a.reuse_lsp, precision=prec,
                    device=dev)
        t = lambda x: torch.tensor(x, dtype=real, device=dev).expand(batch, *torch.tensor(x).shape).clone()
        model.set_topology(
            ut_loc=t(uts),
            bs_loc=t([bs]),
            ut_orientations=t([facing(u, bs) for u in uts]),
            bs_orientations=t([facing(bs, centroid)]),
            ut_velocities=t([[0.3, 0.1, 0.0]] * len(uts)),
            in_state=torch.zeros(batch, len(uts), dtype=torch.bool, device=dev),
        )

        def frame():
            a_, tau = model(s, 1.0 / t_sym)
            h = cir_to_ofdm_channel(freqs, a_, tau, normalize=False)
            if dev != "cpu":
                torch.cuda.synchronize()
            return h

        with torch.no_grad():
            for _ in range(a.warmup):
                h = frame()
            times = []
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                h = frame()
                times.append(time.perf_counter() - t0)
        per = [x / batch * 1e3 for x in times]
        r = {
            "peer": "sionna", "sionna": sionna.__version__, "torch": torch.__version__,
            "threads": torch.get_num_threads(), "device": dev, "precision": prec,
            "lsp_per_frame": not a.reuse_lsp, "batch": batch, "shape": list(h.shape), "dtype": str(h.dtype),
            "ms_per_frame_best": round(min(per), 3), "ms_per_frame_median": round(statistics.median(per), 3),
            "repeat": a.repeat,
        }
        results.append(r)
        if a.json:
            print(json.dumps(r))
        else:
            print(f"batch {batch}: {r['ms_per_frame_median']:.2f} ms/frame median, "
                  f"{r['ms_per_frame_best']:.2f} best ({a.repeat} calls, {prec}, "
                  f"{r['threads']} threads), H {tuple(h.shape)}")


if __name__ == "__main__":
    main()
