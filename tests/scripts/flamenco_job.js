// Compile a job with a Flamenco job type outside Flamenco, for tests/test_farm.py.
//
//     node flamenco_job.js JOB_TYPE.js JOB.json
//
// The job type runs in a fresh V8 context that holds only stand-ins for what Flamenco Manager
// gives a job compiler (`author.Task`, `author.Command`, `print`), so a script that leans on Node
// (`require`, `process`, `console`) fails here as it would in goja. Prints
// {"jobType": JOB_TYPE, "tasks": [{name, type, commands: [{type, parameters}], dependencies}]}
// as JSON; a compile error exits with status 1 and the message on stderr.

"use strict";

const fs = require("fs");
const vm = require("vm");

function makeTask(name, type) {
    // Flamenco requires both; a missing task type would leave the task unassignable.
    if (typeof name !== "string" || !name || typeof type !== "string" || !type) {
        throw new Error("author.Task(name, type) needs two non-empty strings");
    }
    const task = { name: name, type: type, commands: [], dependencies: [] };
    return {
        record: task,
        addCommand(command) {
            if (!command || !command.__command) throw new Error("addCommand takes an author.Command");
            task.commands.push(command.__command);
        },
        addDependency(other) {
            task.dependencies.push(other.record.name);
        },
    };
}

function main() {
    const [scriptPath, jobPath] = process.argv.slice(2);
    const source = fs.readFileSync(scriptPath, "utf8");
    const submitted = JSON.parse(fs.readFileSync(jobPath, "utf8"));
    const log = [];
    const tasks = [];
    const sandbox = {
        author: {
            Task: makeTask,
            Command(type, parameters) {
                if (typeof type !== "string" || typeof parameters !== "object") {
                    throw new Error("author.Command(type, parameters) needs a string and an object");
                }
                return { __command: { type: type, parameters: parameters } };
            },
        },
        print(...parts) {
            log.push(parts.map(String).join(" "));
        },
    };
    const context = vm.createContext(sandbox);
    vm.runInContext(source, context, { filename: scriptPath });
    // A top-level `const` is not a property of the global object; read it by name, as Flamenco does.
    const jobType = vm.runInContext("JOB_TYPE", context);
    const job = {
        name: submitted.name || "job",
        settings: submitted.settings || {},
        metadata: submitted.metadata || {},
        addTask(task) {
            tasks.push(task.record);
        },
    };
    try {
        context.compileJob(job);
    } catch (error) {
        process.stderr.write("compile error: " + String(error) + "\n");
        process.exit(1);
    }
    process.stdout.write(JSON.stringify({ jobType: jobType, tasks: tasks, log: log }) + "\n");
}

main();
