"""The export panel of one tab: write the corrected map, offer the files as downloads, the paper's fix-all demo."""

from __future__ import annotations

import time
from pathlib import Path

from fact.errors import INSUFFICIENT
from fact.geometry import N_CLASSES

DOWNLOAD_ORDER = ("ply", "pcd", "kitti", "tum", "g2o", "csv", "json")


def summary_markdown(s: dict) -> str:
    """The review summary as markdown: predicted (and true) classes before/after, ATE/RPE before/after."""
    keys = [f"I{c}" for c in range(N_CLASSES)] + ["unscored", INSUFFICIENT]
    head = "| | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys) + "\n"
    rows = [("predicted, before", s["classes_before"]), ("predicted, after", s["classes_after"])]
    if "true_classes_before" in s:
        rows += [("true (GT), before", s["true_classes_before"]), ("true (GT), after", s["true_classes_after"])]
    table = head + "\n".join(f"| {name} | " + " | ".join(str(d.get(k, 0)) for k in keys) + " |" for name, d in rows)
    lines = [table, "", "Status: " + ", ".join(f"{k} {v}" for k, v in s["status"].items())]
    if "ate_before" in s:
        a0, a1, r0, r1 = s["ate_before"], s["ate_after"], s["rpe_before"], s["rpe_after"]
        lines += ["", "**Against ground truth** (simulation only)", "",
                  "| | before | after |\n|---|---|---|",
                  f"| ATE rmse | {a0['rmse']:.3f} m | **{a1['rmse']:.3f} m** |",
                  f"| ATE max | {a0['max']:.3f} m | {a1['max']:.3f} m |",
                  f"| RPE trans rmse | {r0['trans_rmse_m']:.3f} m | **{r1['trans_rmse_m']:.3f} m** |",
                  f"| RPE rot rmse | {r0['rot_rmse_deg']:.2f}° | {r1['rot_rmse_deg']:.2f}° |"]  # fmt: skip
    return "\n".join(lines)


class ExportPanel:
    """Export button, downloads, summary and the fix-every-flagged-edge demo."""

    def __init__(self, view):
        self.view, self.app, self.review, self.client = view, view.app, view.review, view.client
        self.files: dict[str, Path] = {}
        gui = self.client.gui
        self.folder = gui.add_folder("Export", expand_by_default=False)
        with self.folder:
            self.export_btn = gui.add_button("Export corrected map", icon="download")
            self.export_md = gui.add_markdown("Writes SCENE/export/: map (PLY, PCD), poses (KITTI, TUM), graph (g2o), "
                                              "review report (CSV, JSON).")  # fmt: skip
            self.download_dd = gui.add_dropdown("File", ("(export first)",), disabled=True)
            self.download_btn = gui.add_button("Download file", disabled=True)
            self.summary_btn = gui.add_button("Show summary")
            self.summary_md = gui.add_markdown("")
            has_gt = self.review.scene.gt_poses is not None
            variants = ("repair", "gt") if has_gt else ("repair",)
            gui.add_markdown(
                "**Fix every suspect edge** (I3–I4, or flagged by the graph's evidence): 'repair' runs the "
                "candidate search on each and applies what is better (FACT's verdict; for a slide FACT cannot "
                "see, the graph decides); 'gt' puts the ground truth in (the paper's demo)"
            )
            self.variant_dd = gui.add_dropdown("Variant", variants, initial_value="repair")
            self.fix_btn = gui.add_button("Fix every flagged edge", icon="tool", color="orange")
        self.export_btn.on_click(lambda e: self.app.spawn(self.export, name="factviz-export", client=self.client))
        self.download_btn.on_click(lambda e: self.download())
        self.summary_btn.on_click(lambda e: self.app.spawn(self.show_summary, client=self.client))
        self.fix_btn.on_click(lambda e: self.app.spawn(self.fix_flagged, name="factviz-fix", client=self.client))

    def refresh(self) -> None:
        """Nothing follows the shared state here but the summary, refreshed on demand."""

    def export(self) -> None:
        """Write SCENE/export/ and list it for download."""
        from factviz.report import export_review

        self.export_btn.disabled = True
        self.export_md.content = "_exporting…_"
        t = time.perf_counter()
        try:
            files = export_review(self.review)
        finally:
            self.export_btn.disabled = False
        self.files = {k: files[k] for k in DOWNLOAD_ORDER if k in files} | {k: v for k, v in files.items()
                                                                          if k not in DOWNLOAD_ORDER}  # fmt: skip
        folder = next(iter(self.files.values())).parent
        listing = ", ".join(f"{p.name} ({p.stat().st_size / 1e6:.1f} MB)" for p in self.files.values())
        self.export_md.content = f"**Export written** in {time.perf_counter() - t:.1f} s to `{folder}`: {listing}"
        names = tuple(p.name for p in self.files.values())
        self.download_dd.options, self.download_dd.value, self.download_dd.disabled = names, names[0], False
        self.download_btn.disabled = False
        self.show_summary()

    def download(self) -> None:
        """Send the chosen export file to this browser."""
        path = next((p for p in self.files.values() if p.name == self.download_dd.value), None)
        if path is None or not path.is_file():
            self.client.add_notification("Nothing to download", "Export first.", auto_close_seconds=4.0)
            return
        self.client.send_file_download(path.name, path.read_bytes(), save_immediately=True)

    def show_summary(self) -> None:
        from factviz.report import summary

        self.summary_md.content = summary_markdown(summary(self.review))

    def fix_flagged(self) -> None:
        """Every flagged edge not yet settled repaired (or replaced by ground truth) in one undoable step."""
        variant = self.variant_dd.value
        self.fix_btn.disabled = True
        try:
            entry = self.review.fix_flagged(variant, client=self.view.cid,
                                            progress=lambda d, n: self.app.progress(f"Fixing flagged edges ({variant})", d, n))  # fmt: skip
        finally:
            self.fix_btn.disabled = False
            self.app.progress(None)
        if entry is None:
            self.client.add_notification(
                "Nothing fixed",
                "No suspect edge left."
                if self.review.last_fix_note == "nothing flagged"
                else f"{self.review.last_fix_note}: no candidate was better.",
                auto_close_seconds=8.0,
            )
            return
        self.client.add_notification("Flagged edges fixed", f"{len(entry.edges)} edges ({entry.note}); tick "
                                     "'Map as opened (before)' to compare. Undo reverts all of them.",
                                     auto_close_seconds=10.0)  # fmt: skip
        self.show_summary()
        self.app.request_rescore()
