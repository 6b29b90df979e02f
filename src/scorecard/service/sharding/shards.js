// The shard proxy's routes about every shard (nginx's njs; nginx.py writes the config that
// loads it). Each shard is asked in JSON through /_scorecard/shard/{name}/; one that does not
// answer, or refuses, makes the whole answer fail: a list missing a shard would look complete.

function ask(r, path) {
    var names = r.variables.scorecard_shards.split(" ");
    return Promise.all(names.map(function (name) {
        return r.subrequest("/_scorecard/shard/" + name + path).then(function (reply) {
            return { name: name, reply: reply };
        });
    }));
}

function send(r, status, body) {
    r.headersOut["Content-Type"] = "application/json";
    r.return(status, JSON.stringify(body));
}

function isJson(reply) {
    var type = reply.headersOut["Content-Type"] || "";
    return type.indexOf("application/json") === 0;
}

// The first shard that did not say 200: its own error (401, 403, ...) goes back as it came;
// no answer at all (nginx's 502/504) becomes a 503 naming the shard.
function refuse(r, answers) {
    for (var i = 0; i < answers.length; i++) {
        var reply = answers[i].reply;
        if (reply.status === 200 && isJson(reply)) {
            continue;
        }
        if (!isJson(reply)) {
            r.headersOut["Retry-After"] = "1";
            send(r, 503, { error: { code: "shard_unavailable",
                message: "shard " + answers[i].name + " does not answer; retry later", field: null } });
            return true;
        }
        if (reply.headersOut["WWW-Authenticate"]) {
            r.headersOut["WWW-Authenticate"] = reply.headersOut["WWW-Authenticate"];
        }
        r.headersOut["Content-Type"] = reply.headersOut["Content-Type"];
        r.return(reply.status, reply.responseText);
        return true;
    }
    return false;
}

// GET /v1/buffers: every shard's buffers, sorted by name.
async function buffers(r) {
    var answers = await ask(r, "/v1/buffers");
    if (refuse(r, answers)) {
        return;
    }
    var all = [];
    for (var i = 0; i < answers.length; i++) {
        all = all.concat(JSON.parse(answers[i].reply.responseText).buffers);
    }
    all.sort(function (a, b) { return a.name < b.name ? -1 : (a.name > b.name ? 1 : 0); });
    send(r, 200, { buffers: all });
}

// GET /readyz: ready when every shard is; `buffers` counts them all.
async function ready(r) {
    var answers = await ask(r, "/readyz");
    var total = 0;
    for (var i = 0; i < answers.length; i++) {
        var reply = answers[i].reply;
        if (reply.status === 503 && isJson(reply)) {  // loading, or a store that failed: as it came
            r.headersOut["Content-Type"] = "application/json";
            r.return(503, reply.responseText);
            return;
        }
        if (refuse(r, [answers[i]])) {
            return;
        }
        total += JSON.parse(reply.responseText).buffers;
    }
    send(r, 200, { status: "ready", buffers: total });
}

export default { buffers: buffers, ready: ready };
