// BumpLab Bake: a Flamenco 3 job type that splits one `bumplab bake` batch over workers.
//
// Each task runs `{blender} {blenderArgs} --command bumplab bake INPUT... -o OUT ... --slice K/N`.
// Every worker plans the whole batch itself and keeps slice K of N; `bumplab bake` makes that
// partition the same on every machine (it depends on the arguments and on the names under each
// input folder, not on where the storage is mounted), so the tasks need no file list from here
// and the job compiler never touches the file system.
//
// Flamenco runs this file in goja, not Node: only plain ECMAScript and Flamenco's own globals
// (`author`, `print`) are used, in ES5 style apart from the `const JOB_TYPE` Flamenco looks up.
// Install: see farm/README.md.

const JOB_TYPE = {
    label: "BumpLab Bake",
    description: "Height maps to tangent-space normal maps with BumpLab, one batch split over workers",
    settings: [
        { key: "inputs", type: "string", subtype: "dir_path", required: true,
          description: "Folder of height maps, image file or .toml/.json job file on shared storage; " +
                       "several separated by ';'" },
        { key: "output", type: "string", subtype: "dir_path", required: true,
          description: "Output folder on shared storage; folder inputs keep their layout below it" },
        { key: "pattern", type: "string", default: "",
          description: "Only files matching these globs, separated by ';' (empty: every PNG, TIFF and EXR)" },
        { key: "name", type: "string", default: "",
          description: "Output name pattern: {stem}, {name}, {ext} (empty: {stem}_normal{ext})" },
        { key: "filter", type: "string", default: "sobel",
          choices: ["central", "prewitt", "sobel", "scharr", "sobel5", "spectral"],
          description: "Derivative filter" },
        { key: "scale", type: "float", default: 0.02,
          description: "Height in metres of a height value of 1" },
        { key: "convention", type: "string", default: "opengl", choices: ["opengl", "directx"],
          description: "Green channel: opengl (Y+, Blender) or directx (Y-)" },
        { key: "depth", type: "string", default: "auto", choices: ["auto", "8", "16", "half", "float"],
          description: "Output depth (auto: half for .exr names, else 16-bit)" },
        { key: "slices", type: "int32", default: 4,
          description: "Number of tasks the batch is split into (at most one per map is useful)" },
        { key: "jobs", type: "int32", default: 0,
          description: "Bake processes per worker (0: one per core of the worker)" },
        { key: "force", type: "bool", default: false,
          description: "Rebuild outputs that are up to date" },
        { key: "extra_args", type: "string", default: "",
          description: "More `bumplab bake` options, e.g. --texel-size 0.001 --no-wrap (quotes group words)" },
    ]
};

function compileJob(job) {
    var slices = wholeNumber(setting(job, "slices"), "slices", 1);
    var jobs = wholeNumber(setting(job, "jobs"), "jobs", 0);
    var common = bakeArguments(job);
    print("BumpLab Bake: " + slices + " task(s) of `bumplab bake " + common.join(" ") + "`");
    for (var k = 1; k <= slices; k++) {
        var args = ["--command", "bumplab", "bake"].concat(common, ["--slice", k + "/" + slices]);
        if (jobs > 0) {
            args.push("--jobs", String(jobs));
        }
        var task = author.Task("bake-" + k + "-of-" + slices, "blender");
        // blender-render rather than exec: the worker then finds Blender through {blender} as for
        // renders, and `{blenderArgs}` (by default "-b -y") keeps the farm's usual flags.
        task.addCommand(author.Command("blender-render", {
            exe: "{blender}",
            exeArgs: "{blenderArgs}",
            argsBefore: [],
            blendfile: "", // no file to open: `--command` does the work
            args: args,
        }));
        job.addTask(task);
    }
}

// The arguments every slice shares: inputs, output and options.
function bakeArguments(job) {
    var inputs = splitList(setting(job, "inputs"));
    var output = trim(String(setting(job, "output") || ""));
    if (inputs.length === 0) {
        throw "BumpLab Bake: no inputs given";
    }
    if (!output) {
        throw "BumpLab Bake: no output folder given";
    }
    var args = inputs.concat(["-o", output]);
    var patterns = splitList(setting(job, "pattern"));
    for (var i = 0; i < patterns.length; i++) {
        args.push("--pattern", patterns[i]);
    }
    var name = trim(String(setting(job, "name") || ""));
    if (name) {
        args.push("--name", name);
    }
    var scale = Number(setting(job, "scale"));
    if (!isFinite(scale)) {
        throw "BumpLab Bake: scale must be a number, got " + setting(job, "scale");
    }
    // String(number) is the shortest text that reads back as the same double, as in Python,
    // so a farm bake records the same scale as a local one and is byte-identical to it.
    args.push("--filter", choice(job, "filter"), "--scale", String(scale),
              "--convention", choice(job, "convention"));
    var depth = choice(job, "depth");
    if (depth !== "auto") {
        args.push("--depth", depth);
    }
    if (setting(job, "force") === true) {
        args.push("--force");
    }
    var extra = splitWords(String(setting(job, "extra_args") || ""));
    for (var j = 0; j < extra.length; j++) {
        if (/^--(slice|jobs)(=|$)/.test(extra[j]) || extra[j] === "-j") {
            throw "BumpLab Bake: set " + extra[j] + " through the job's settings, not the extra arguments";
        }
    }
    return args.concat(extra);
}

// A setting's value, or its JOB_TYPE default when the submitter left it out.
function setting(job, key) {
    var settings = job.settings || {};
    if (settings[key] !== undefined && settings[key] !== null) {
        return settings[key];
    }
    for (var i = 0; i < JOB_TYPE.settings.length; i++) {
        if (JOB_TYPE.settings[i].key === key) {
            return JOB_TYPE.settings[i].default;
        }
    }
    return undefined;
}

function choice(job, key) {
    var value = String(setting(job, key)).toLowerCase();
    for (var i = 0; i < JOB_TYPE.settings.length; i++) {
        var spec = JOB_TYPE.settings[i];
        if (spec.key === key && spec.choices.indexOf(value) < 0) {
            throw "BumpLab Bake: " + key + " must be one of " + spec.choices.join(", ") + ", got " + value;
        }
    }
    return value;
}

function wholeNumber(value, key, least) {
    var number = Number(value);
    if (!isFinite(number) || Math.floor(number) !== number || number < least) {
        throw "BumpLab Bake: " + key + " must be a whole number of at least " + least + ", got " + value;
    }
    return number;
}

function trim(text) {
    return text.replace(/^\s+|\s+$/g, "");
}

// "a; b;" -> ["a", "b"]
function splitList(value) {
    var parts = String(value === undefined || value === null ? "" : value).split(";");
    var out = [];
    for (var i = 0; i < parts.length; i++) {
        var part = trim(parts[i]);
        if (part) {
            out.push(part);
        }
    }
    return out;
}

// Words separated by white space; single or double quotes group words (no escapes).
function splitWords(text) {
    var words = [];
    var word = null;
    var quote = null;
    for (var i = 0; i < text.length; i++) {
        var c = text.charAt(i);
        if (quote) {
            if (c === quote) {
                quote = null;
            } else {
                word += c;
            }
        } else if (c === "'" || c === "\"") {
            quote = c;
            word = word === null ? "" : word;
        } else if (/\s/.test(c)) {
            if (word !== null) {
                words.push(word);
                word = null;
            }
        } else {
            word = (word === null ? "" : word) + c;
        }
    }
    if (quote) {
        throw "BumpLab Bake: unbalanced " + quote + " in extra_args";
    }
    if (word !== null) {
        words.push(word);
    }
    return words;
}
