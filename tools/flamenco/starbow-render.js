// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3 job type: a Starbow animation rendered in chunks of frames.
//
// Install: copy this file into the `scripts/` folder next to the Flamenco Manager executable
// and restart the Manager; the Blender add-on then offers "Starbow Render" as a job type.
// Every task runs one `starbow render SCENE.blend --frames A-B --output ROOT/frame_####.png
// --skip-existing` (one process per chunk: Blender starts once per chunk, and a re-queued or
// retried task renders only the frames that are still missing).  `starbow` must be on the
// workers' PATH (or set "Starbow executable"), with the .blend and the output root on shared
// storage at the same paths.  Exit status: 0 done, 2 bad input (one line in the task log),
// 1 an internal error; Flamenco fails the task on any non-zero status and retries it.

const JOB_TYPE = {
    label: "Starbow Render",
    description: "Render what a camera moving near the speed of light sees, in chunks of frames",
    settings: [
        {
            key: "frames", type: "string", required: true,
            eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
            evalInfo: {showLinkButton: true, description: "Scene frame range"},
            description: "Frames to render: A-B, or several ranges separated by commas",
        },
        {
            key: "chunk_size", type: "int32", default: 24, propargs: {min: 1, max: 10000},
            description: "Frames per task: one Starbow process renders a chunk",
        },
        {
            key: "render_output_root", type: "string", subtype: "dir_path", required: true,
            visible: "submission",
            description: "Folder of the frames (shared storage), frame_####.png inside it",
        },
        {
            key: "output_name", type: "string", default: "frame_####.png",
            visible: "submission",
            description: "File name of a frame: #### is the frame number; .png or .exr",
        },
        {
            key: "starbow_exe", type: "string", default: "starbow", visible: "submission",
            description: "The starbow command on the workers",
        },
        {
            key: "extra_args", type: "string", default: "", visible: "submission",
            description: "More `starbow render` options, e.g. --samples 64 --engine cycles",
        },
        {
            key: "blendfile", type: "string", required: true, eval: "bpy.data.filepath",
            description: "The .blend to render", visible: "web",
        },
    ],
};

// "1-10,20-25" → [[1, 10], [20, 25]]; throws on anything else.
function starbowRanges(text) {
    const out = [];
    for (const part of String(text).split(",")) {
        const m = part.trim().match(/^(-?\d+)(?:\s*(?:-|\.\.)\s*(-?\d+))?$/);
        if (!m) throw `frames must look like A-B or A-B,C-D, got "${text}"`;
        const a = parseInt(m[1], 10);
        const b = m[2] === undefined ? a : parseInt(m[2], 10);
        if (b < a) throw `frame range "${part.trim()}" ends before it starts`;
        out.push([a, b]);
    }
    return out;
}

// [[1, 50]], 24 → [[1, 24], [25, 48], [49, 50]] (a chunk never spans two ranges).
function starbowChunks(ranges, size) {
    size = Math.max(1, Math.floor(size || 1));
    const out = [];
    for (const [a, b] of ranges) {
        for (let s = a; s <= b; s += size) out.push([s, Math.min(b, s + size - 1)]);
    }
    return out;
}

function starbowJoin(folder, name) {
    return String(folder).replace(/[\\/]+$/, "") + "/" + name;
}

function compileJob(job) {
    const settings = job.settings;
    const name = settings.output_name || "frame_####.png";
    if (!/#/.test(name)) throw "output_name needs #### for the frame number";
    if (!/\.(png|exr)$/i.test(name)) throw "output_name must end in .png or .exr";
    const output = starbowJoin(settings.render_output_root, name);
    const extra = String(settings.extra_args || "").split(/\s+/).filter((s) => s.length);
    for (const [a, b] of starbowChunks(starbowRanges(settings.frames), settings.chunk_size)) {
        const frames = `${a}-${b}`;
        const task = author.Task(`render-${frames}`, "blender");
        task.addCommand(author.Command("exec", {
            exe: settings.starbow_exe || "starbow",
            args: ["render", settings.blendfile, "--frames", frames, "--output", output,
                   "--skip-existing", ...extra],
        }));
        job.addTask(task);
    }
}
