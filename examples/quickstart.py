# %% [markdown]
# # raysplit quick start
# Render the Marschner–Lobb volume with three narrow transfer-function peaks, compare the
# controlled-precision `split` method with constant stepping against the f64 reference, and
# look at the error images. Run it as a script or cell by cell (`# %%`) in Jupyter/VS Code.

# %%

import raysplit as rs

vol = rs.marschner_lobb(64)
tf = rs.TransferFunction.peaks(
    [0.25, 0.5, 0.75], 0.002, 1000.0, [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]
)
cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=256, height=256)

# %%
ref = rs.render(vol, tf, cam, method="reference")
split = rs.render(vol, tf, cam, method="split", tolerance=1e-3)
step = rs.render(vol, tf, cam, method="stepping", step=0.1)
for name, img in [("split 1e-3", split), ("stepping 0.1", step)]:
    print(f"{name:>13}: max error {rs.metrics.max_abs(img, ref):.2e}, PSNR {rs.metrics.psnr(img, ref):.1f} dB")

# %%
rs.save_image("quickstart.png", split)
try:
    import matplotlib.pyplot as plt
except ImportError:
    plt = None
if plt is not None:
    fig, ax = plt.subplots(1, 3, figsize=(12, 4))
    ax[0].imshow(rs.to_srgb8(split))
    ax[0].set_title("split, ε = 1e-3")
    ax[1].imshow(rs.metrics.pixel_error(split, ref) ** 0.3, vmin=0, vmax=1)
    ax[1].set_title("split error$^{0.3}$")
    ax[2].imshow(rs.metrics.pixel_error(step, ref) ** 0.3, vmin=0, vmax=1)
    ax[2].set_title("stepping 0.1 error$^{0.3}$")
    for a in ax:
        a.axis("off")
    fig.savefig("quickstart-errors.png", dpi=80, bbox_inches="tight")
    print("wrote quickstart.png and quickstart-errors.png")
