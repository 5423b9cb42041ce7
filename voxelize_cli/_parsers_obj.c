/* Part of _parsers.c: the Wavefront OBJ parser (parse_obj, and obj_libraries, which walks the same lines for
 * the MTL libraries only), its chunks on threads and the unwelding of corners. */

/* ---------------------------------------------------------------- the OBJ parser */

enum { E_NONE, E_COUNT, E_NUMBER, E_CORNER, E_ZERO, E_HUGE, E_RANGE, E_MATERIALS };

#define MAX_SKIPPED 100 /* faces of < 3 corners reported one by one; the rest are counted */
#define MAX_TOKENS 8 /* a v line has at most 7 numbers */

/* Problems in `v` or `vt` lines, which the Python reader found only after the whole file (by number
 * count, smallest first, then in file order): per count, its first line and the first line whose numbers
 * do not read. Line 0: none. */
#define COUNTS 9
/* a corner's texture coordinate index when it has none: no index resolves to it (a relative index that
 * resolves to -1, before the first vt, is an error like any other out of range) */
#define NO_TEXTURE INT64_MIN

typedef struct {
    int64_t first_line[COUNTS], bad_line[COUNTS];
    text bad_text[COUNTS];
    int64_t big_count, big_line; /* the smallest count >= COUNTS */
} row_errors;

typedef struct {
    /* geometry as read */
    column positions; /* float64 x3 */
    column colors;    /* float64 x3, rows without colours 1.0; allocated at the first coloured vertex */
    column uvs;       /* float64 x2, NaN where the line had one value */
    column corner_v;  /* int64: 0-based vertex index (unchecked: forward references allowed) */
    column corner_t;  /* int64: 0-based texture coordinate index, NO_TEXTURE for none */
    column sizes;     /* int64 corners per face */
    column material;  /* int32 material per face */
    column face_line; /* int64 line of each face */
    names materials, libraries;
    int64_t current, max_libraries;
    int64_t *library_line; /* the line naming each library (max_libraries + 1 of them at most) */
    int64_t skipped, skipped_line[MAX_SKIPPED], skipped_size[MAX_SKIPPED];
    row_errors v_errors, vt_errors;
    /* the first error */
    int error;
    int64_t error_line;
    const char *what;           /* "v", "vt", "vertex", "texture coordinate" */
    int64_t error_value;        /* E_COUNT: numbers; E_RANGE: index */
    int64_t error_count;        /* E_RANGE: how many are defined */
    text error_text;            /* the line's rest (E_NUMBER) or corner (E_CORNER, E_HUGE) */
    kept_error python_error;    /* from float() or int() on a rare token */
    char *scratch;              /* a continued line, joined */
    size_t scratch_len, scratch_cap;
    /* a chunk after the first: its material starts unknown (-1), and its negative indices are relative to
     * its own rows until the chunks are merged: these columns list those corners (int64 offsets) */
    int later_chunk;
    column relative_v, relative_t;
    int libraries_only; /* obj_libraries: every statement but mtllib is passed over */
    int64_t lines; /* lines walked */
} obj_state;

static int set_error(obj_state *s, int kind, int64_t line, const char *what, int64_t value, const unsigned char *text,
                     size_t n) {
    s->error = kind, s->error_line = line, s->what = what, s->error_value = value;
    if (text && !text_copy(&s->error_text, text, n)) return -1;
    return 0;
}

/* Split [p, end) into at most MAX_TOKENS token spans; the return is the number of tokens in all. */
static int64_t tokens_of(const unsigned char *p, const unsigned char *end, const unsigned char **start,
                         size_t *len) {
    int64_t count = 0;
    for (p = skip_space(p, end); p < end; p = skip_space(p, end)) {
        const unsigned char *q = skip_token(p, end);
        if (count < MAX_TOKENS) start[count] = p, len[count] = (size_t)(q - p);
        count++;
        p = q;
    }
    return count;
}

static int valid_count(int64_t count, int is_v) {
    return is_v ? (count == 3 || count == 4 || count == 6 || count == 7) : (count >= 1 && count <= 3);
}

/* A `v` or `vt` statement: a row is stored whatever its problems (they are reported after the whole
 * file, and negative indices count every row). 0 fine, -1 Python error or out of memory. */
static int vertex_line(obj_state *s, const unsigned char *rest, const unsigned char *end, int64_t line, int is_v) {
    const unsigned char *tok[MAX_TOKENS];
    size_t len[MAX_TOKENS];
    int64_t count = tokens_of(rest, end, tok, len);
    row_errors *errors = is_v ? &s->v_errors : &s->vt_errors;
    if (count < COUNTS) {
        if (!errors->first_line[count]) errors->first_line[count] = line;
    } else if (!errors->big_count || count < errors->big_count) {
        errors->big_count = count, errors->big_line = line;
    }
    double value[MAX_TOKENS];
    for (int i = 0; i < MAX_TOKENS; i++) value[i] = NAN;
    if (valid_count(count, is_v))
        for (int64_t i = 0; i < count; i++) {
            int r = read_float(&s->python_error, tok[i], len[i], &value[i]);
            if (r < 0) return -1;
            if (r == 0) {
                if (!errors->bad_line[count]) {
                    const unsigned char *start = skip_space(rest, end);
                    errors->bad_line[count] = line;
                    if (!text_copy(&errors->bad_text[count], start, (size_t)(strip_end(start, end) - start))) return -1;
                }
                break;
            }
        }
    if (!is_v) {
        if (!column_reserve(&s->uvs, 1)) return -1;
        double *uv = (double *)s->uvs.data + 2 * s->uvs.len++;
        uv[0] = value[0], uv[1] = value[1];
        return 0;
    }
    size_t row = s->positions.len;
    if (!column_reserve(&s->positions, 1)) return -1;
    memcpy((double *)s->positions.data + 3 * row, value, 3 * sizeof(double));
    s->positions.len++;
    /* a row has a colour where its blue reads as a number (as the Python reader tested it); others are white */
    int colored = count >= 6 && !isnan(value[5]);
    if (colored && !s->colors.data) { /* the first coloured vertex: the ones before it are white */
        if (!column_init(&s->colors, 3 * sizeof(double), row + 64)) return -1;
        for (size_t i = 0; i < 3 * row; i++) ((double *)s->colors.data)[i] = 1.0;
        s->colors.len = row;
    }
    if (s->colors.data) {
        if (!column_reserve(&s->colors, 1)) return -1;
        double *rgb = (double *)s->colors.data + 3 * s->colors.len++;
        for (int k = 0; k < 3; k++) rgb[k] = colored ? value[3 + k] : 1.0;
    }
    return 0;
}

/* The Python reader's first complaint about v (then vt) rows, recorded as the error; 1 if there was one. */
static int row_error(obj_state *s, row_errors *errors, int is_v) {
    const char *what = is_v ? "v" : "vt";
    for (int64_t n = 0; n < COUNTS; n++) {
        if (!errors->first_line[n]) continue;
        if (!valid_count(n, is_v)) {
            s->error = E_COUNT, s->error_line = errors->first_line[n], s->what = what, s->error_value = n;
            return 1;
        }
        if (errors->bad_line[n]) {
            s->error = E_NUMBER, s->error_line = errors->bad_line[n], s->what = what;
            s->error_text = errors->bad_text[n];
            errors->bad_text[n].data = NULL;
            return 1;
        }
    }
    if (errors->big_count) {
        s->error = E_COUNT, s->error_line = errors->big_line, s->what = what, s->error_value = errors->big_count;
        return 1;
    }
    return 0;
}

/* One index of a corner, already read: resolved to 0-based, or an error recorded (returns 1). */
static int resolve(obj_state *s, int64_t index, int huge, int64_t count, int64_t line, const char *what,
                   const unsigned char *corner, size_t n, int64_t *out) {
    const int64_t limit = (int64_t)1 << 62;
    if (huge || index > limit || index < -limit) {
        if (set_error(s, E_HUGE, line, what, 0, corner, n) < 0) return -1;
        return 1;
    }
    if (index == 0) {
        s->error = E_ZERO, s->error_line = line, s->what = what;
        return 1;
    }
    *out = index > 0 ? index - 1 : count + index;
    return 0;
}

/* An `f` statement. 0 fine (or an error recorded), -1 Python error or out of memory. */
static int face_line(obj_state *s, const unsigned char *rest, const unsigned char *end, int64_t line) {
    int64_t corners = 0;
    for (const unsigned char *p = skip_space(rest, end); p < end; p = skip_space(skip_token(p, end), end)) corners++;
    if (corners < 3) {
        if (s->skipped < MAX_SKIPPED) s->skipped_line[s->skipped] = line, s->skipped_size[s->skipped] = corners;
        s->skipped++;
        return 0;
    }
    if (!column_reserve(&s->corner_v, (size_t)corners) ||
        (s->corner_t.data && !column_reserve(&s->corner_t, (size_t)corners)) || !column_reserve(&s->sizes, 1) ||
        !column_reserve(&s->material, 1) || !column_reserve(&s->face_line, 1))
        return -1;
    int64_t *cv = (int64_t *)s->corner_v.data + s->corner_v.len;
    int64_t *ct = s->corner_t.data ? (int64_t *)s->corner_t.data + s->corner_t.len : NULL;
    int64_t n_v = (int64_t)s->positions.len, n_vt = (int64_t)s->uvs.len, k = 0;
    for (const unsigned char *p = skip_space(rest, end); p < end; p = skip_space(p, end), k++) {
        const unsigned char *q = skip_token(p, end);
        const unsigned char *slash = memchr(p, '/', (size_t)(q - p));
        const unsigned char *v_end = slash ? slash : q;
        const unsigned char *t_start = slash ? slash + 1 : q, *t_end = t_start;
        while (t_end < q && *t_end != '/') t_end++;
        int64_t vi = 0, ti = 0;
        int v_huge = 0, t_huge = 0, has_t = t_end > t_start, r;
        if ((r = read_int(&s->python_error, p, (size_t)(v_end - p), &vi, &v_huge)) <= 0 ||
            (has_t && (r = read_int(&s->python_error, t_start, (size_t)(t_end - t_start), &ti, &t_huge)) <= 0)) {
            if (r < 0) return -1;
            return set_error(s, E_CORNER, line, NULL, 0, p, (size_t)(q - p));
        }
        if ((r = resolve(s, vi, v_huge, n_v, line, "vertex", p, (size_t)(v_end - p), &cv[k])) != 0)
            return r < 0 ? -1 : 0;
        if (has_t && !ct) { /* the first texture coordinate: the corners before it have none */
            size_t before = s->corner_v.len + (size_t)k;
            if (!column_init(&s->corner_t, sizeof(int64_t), before + (size_t)corners + 1024)) return -1;
            for (size_t i = 0; i < before; i++) ((int64_t *)s->corner_t.data)[i] = NO_TEXTURE;
            s->corner_t.len = s->corner_v.len;
            ct = (int64_t *)s->corner_t.data + s->corner_t.len;
        }
        if (ct) ct[k] = NO_TEXTURE;
        if (has_t && (r = resolve(s, ti, t_huge, n_vt, line, "texture coordinate", t_start,
                                  (size_t)(t_end - t_start), &ct[k])) != 0)
            return r < 0 ? -1 : 0;
        if (s->later_chunk && ((vi < 0 && !column_append_i64(&s->relative_v, (int64_t)s->corner_v.len + k)) ||
                               (has_t && ti < 0 && !column_append_i64(&s->relative_t, (int64_t)s->corner_v.len + k))))
            return -1;
        p = q;
    }
    s->corner_v.len += (size_t)corners;
    if (ct) s->corner_t.len += (size_t)corners;
    ((int64_t *)s->sizes.data)[s->sizes.len++] = corners;
    ((int32_t *)s->material.data)[s->material.len++] = (int32_t)s->current;
    ((int64_t *)s->face_line.data)[s->face_line.len++] = line;
    return 0;
}

/* One logical line (continuations joined, no newline). 0 fine, -1 Python error or out of memory. */
static int statement(obj_state *s, const unsigned char *p, const unsigned char *end, int64_t line) {
    const unsigned char *hash = memchr(p, '#', (size_t)(end - p));
    if (hash) end = hash;
    p = skip_space(p, end);
    if (p == end) return 0;
    const unsigned char *key_end = skip_token(p, end);
    size_t key = (size_t)(key_end - p);
    const unsigned char *rest = skip_space(key_end, end);
    if (s->libraries_only && !(key == 6 && memcmp(p, "mtllib", 6) == 0)) return 0;
    if (key == 1 && p[0] == 'v') return vertex_line(s, rest, end, line, 1);
    if (key == 1 && p[0] == 'f') return face_line(s, rest, end, line);
    if (key == 2 && p[0] == 'v' && p[1] == 't') return vertex_line(s, rest, end, line, 0);
    if (key == 6 && memcmp(p, "usemtl", 6) == 0) {
        int64_t index = names_put(&s->materials, rest, (size_t)(strip_end(rest, end) - rest));
        if (index < 0) return -1;
        if (index > INT32_MAX) return set_error(s, E_MATERIALS, line, "usemtl", index, NULL, 0);
        s->current = index;
    } else if (key == 6 && memcmp(p, "mtllib", 6) == 0) {
        /* a library named again is read once; past the cap the names are only counted as one more */
        size_t before = names_count(&s->libraries);
        if ((int64_t)before <= s->max_libraries) {
            if (names_put(&s->libraries, rest, (size_t)(strip_end(rest, end) - rest)) < 0) return -1;
            if (names_count(&s->libraries) > before) s->library_line[before] = line;
        }
    }
    return 0;
}

static int joined_append(obj_state *s, const unsigned char *p, size_t n, int space) {
    if (s->scratch_len + n + 1 > s->scratch_cap) {
        size_t cap = s->scratch_cap ? s->scratch_cap : 256;
        while (cap < s->scratch_len + n + 1) cap *= 2;
        char *grown = realloc(s->scratch, cap);
        if (!grown) return 0;
        s->scratch = grown, s->scratch_cap = cap;
    }
    memcpy(s->scratch + s->scratch_len, p, n);
    s->scratch_len += n;
    if (space) s->scratch[s->scratch_len++] = ' ';
    return 1;
}

/* Walk the lines; 0 done (maybe with s->error), -1 Python error or out of memory. */
static int parse_lines(obj_state *s, const unsigned char *p, const unsigned char *end) {
    int64_t line = 0;
    while (p < end && !s->error) {
        const unsigned char *stop = p;
        while (stop < end && *stop != '\n' && *stop != '\r') stop++;
        const unsigned char *next = stop;
        if (next < end) next += (*next == '\r' && next + 1 < end && next[1] == '\n') ? 2 : 1;
        line++;
        if (stop > p && stop[-1] == '\\') { /* continued: joined with a space, handled with the last part */
            if (!joined_append(s, p, (size_t)(stop - p - 1), 1)) return -1;
        } else if (s->scratch_len) {
            if (!joined_append(s, p, (size_t)(stop - p), 0)) return -1;
            int r = statement(s, (unsigned char *)s->scratch, (unsigned char *)s->scratch + s->scratch_len, line);
            s->scratch_len = 0;
            if (r < 0) return -1;
        } else if (statement(s, p, stop, line) < 0) {
            return -1;
        }
        p = next;
    }
    s->lines = line;
    return 0; /* a continuation at the very end is dropped, as the Python reader dropped it */
}

/* ---------------------------------------------------------------- unwelding */

static inline uint64_t corner_hash(int64_t v, int64_t t, int64_t m) {
    uint64_t h = (uint64_t)v * 0x9E3779B97F4A7C15ULL;
    h ^= ((uint64_t)(t + 1) + 0x632BE59BD9B4E019ULL + (h << 6) + (h >> 2)) * 0xC2B2AE3D27D4EB4FULL;
    h ^= ((uint64_t)m + 0x165667B19E3779F9ULL + (h << 6) + (h >> 2)) * 0x27D4EB2F165667C5ULL;
    return h ^ (h >> 29);
}

/* Check every index against the final counts (vertices first, as the Python reader did). 0 fine or
 * an error recorded. */
static void check_ranges(obj_state *s) {
    const int64_t *sizes = (const int64_t *)s->sizes.data, *lines = (const int64_t *)s->face_line.data;
    for (int pass = 0; pass < 2 && !s->error; pass++) {
        const int64_t *idx = (const int64_t *)(pass ? s->corner_t.data : s->corner_v.data);
        if (!idx) break; /* no corner has a texture coordinate */
        int64_t count = (int64_t)(pass ? s->uvs.len : s->positions.len);
        size_t c = 0;
        for (size_t f = 0; f < s->sizes.len && !s->error; f++)
            for (int64_t k = 0; k < sizes[f]; k++, c++)
                if ((idx[c] >= count || idx[c] < 0) && !(pass && idx[c] == NO_TEXTURE)) {
                    s->error = E_RANGE, s->error_line = lines[f], s->error_value = idx[c], s->error_count = count;
                    s->what = pass ? "texture coordinate" : "vertex";
                    break;
                }
    }
}

static inline int append_vertex(column *out_v, column *out_t, column *out_m, int64_t v, int64_t t, int64_t m) {
    if (!column_reserve(out_v, 1) || !column_reserve(out_t, 1) || !column_reserve(out_m, 1)) return 0;
    ((int64_t *)out_v->data)[out_v->len++] = v;
    ((int64_t *)out_t->data)[out_t->len++] = t;
    ((int32_t *)out_m->data)[out_m->len++] = (int32_t)m;
    return 1;
}

/* One output vertex per distinct (v, vt, material) corner, in order of first use: the unique corners
 * go to out_v/out_t/out_m, and corner_v is overwritten with each corner's output vertex. Each position's
 * first corner is found through `first` (most positions have just one); the others through a hash
 * table. 0 on success, -1 out of memory. */
static int unweld(obj_state *s, column *out_v, column *out_t, column *out_m) {
    size_t n_v = s->positions.len, cap = 64, mask = cap - 1, c = 0;
    if (!column_init(out_v, sizeof(int64_t), n_v + 1) || !column_init(out_t, sizeof(int64_t), n_v + 1) ||
        !column_init(out_m, sizeof(int32_t), n_v + 1))
        return -1;
    int64_t *first = malloc((n_v + 1) * sizeof(int64_t)), *slots = calloc(cap, sizeof(int64_t)); /* slots: +1 */
    if (!first || !slots) {
        free(first), free(slots);
        return -1;
    }
    for (size_t i = 0; i < n_v; i++) first[i] = -1;
    size_t in_table = 0;
    int64_t *cv = (int64_t *)s->corner_v.data;
    const int64_t *ct = (const int64_t *)s->corner_t.data, *sizes = (const int64_t *)s->sizes.data;
    const int32_t *mat = (const int32_t *)s->material.data;
    int ok = 1;
    for (size_t f = 0; f < s->sizes.len && ok; f++) {
        int64_t m = mat[f];
        for (int64_t k = 0; k < sizes[f]; k++, c++) {
            int64_t v = cv[c], t = ct && ct[c] != NO_TEXTURE ? ct[c] : -1, found = first[v];
            int64_t *uv = (int64_t *)out_v->data, *ut = (int64_t *)out_t->data;
            int32_t *um = (int32_t *)out_m->data;
            if (found >= 0 && !(ut[found] == t && um[found] == m)) { /* another corner of this position */
                size_t slot = corner_hash(v, t, m) & mask;
                found = -1;
                while (slots[slot]) {
                    int64_t i = slots[slot] - 1;
                    if (uv[i] == v && ut[i] == t && um[i] == m) {
                        found = i;
                        break;
                    }
                    slot = (slot + 1) & mask;
                }
                if (found < 0) {
                    if (!append_vertex(out_v, out_t, out_m, v, t, m)) {
                        ok = 0;
                        break;
                    }
                    found = (int64_t)out_v->len - 1;
                    uv = (int64_t *)out_v->data, ut = (int64_t *)out_t->data, um = (int32_t *)out_m->data;
                    slots[slot] = found + 1;
                    if (2 * ++in_table > cap) { /* keep the load under 1/2 */
                        size_t grown = 2 * cap;
                        int64_t *more = calloc(grown, sizeof(int64_t));
                        if (!more) {
                            ok = 0;
                            break;
                        }
                        for (size_t j = 0; j < cap; j++) {
                            if (!slots[j]) continue;
                            int64_t i = slots[j] - 1;
                            size_t to = corner_hash(uv[i], ut[i], um[i]) & (grown - 1);
                            while (more[to]) to = (to + 1) & (grown - 1);
                            more[to] = i + 1;
                        }
                        free(slots);
                        slots = more, cap = grown, mask = cap - 1;
                    }
                }
            } else if (found < 0) { /* the position's first corner */
                if (!append_vertex(out_v, out_t, out_m, v, t, m)) {
                    ok = 0;
                    break;
                }
                found = first[v] = (int64_t)out_v->len - 1;
            }
            cv[c] = found;
        }
    }
    free(first), free(slots);
    return ok ? 0 : -1;
}

/* ---------------------------------------------------------------- entry point */

static void state_free(obj_state *s) {
    column *cols[] = {&s->positions, &s->colors, &s->uvs, &s->corner_v, &s->corner_t, &s->sizes, &s->material,
                      &s->face_line};
    for (size_t i = 0; i < sizeof cols / sizeof *cols; i++) free(cols[i]->data), cols[i]->data = NULL;
    names_free(&s->materials), names_free(&s->libraries);
    free(s->scratch);
    free(s->library_line);
    free(s->relative_v.data), free(s->relative_t.data);
    text_free(&s->error_text);
    for (int i = 0; i < COUNTS; i++) text_free(&s->v_errors.bad_text[i]), text_free(&s->vt_errors.bad_text[i]);
    Py_XDECREF(s->python_error.type), Py_XDECREF(s->python_error.value), Py_XDECREF(s->python_error.traceback);
}

static PyObject *error_tuple(obj_state *s) {
    static const char *kinds[] = {"", "count", "number", "corner", "zero", "huge", "range", "materials"};
    PyObject *text = s->error_text.data ? PyBytes_FromStringAndSize(s->error_text.data, (Py_ssize_t)s->error_text.len)
                                        : (Py_INCREF(Py_None), Py_None);
    if (!text) return NULL;
    return Py_BuildValue("(sLzLLN)", kinds[s->error], (long long)s->error_line, s->what, (long long)s->error_value,
                         (long long)s->error_count, text);
}

static int state_init(obj_state *s, int64_t max_libraries, int later_chunk) {
    memset(s, 0, sizeof *s);
    s->max_libraries = max_libraries;
    s->later_chunk = later_chunk;
    s->current = later_chunk ? -1 : 0; /* -1: whatever material the chunks before end with */
    return column_init(&s->positions, 3 * sizeof(double), 1024) && column_init(&s->uvs, 2 * sizeof(double), 64) &&
           column_init(&s->corner_v, sizeof(int64_t), 1024) && column_init(&s->sizes, sizeof(int64_t), 256) &&
           column_init(&s->material, sizeof(int32_t), 256) && column_init(&s->face_line, sizeof(int64_t), 256) &&
           names_init(&s->materials) && names_init(&s->libraries) &&
           names_put(&s->materials, (const unsigned char *)"", 0) == 0 &&
           (s->library_line = malloc(((size_t)max_libraries + 1) * sizeof(int64_t))) != NULL;
}

/* Where chunk b's rows go among all the chunks' (its rows before), and what its own numbers mean there. */
typedef struct {
    size_t v, vt, corners, faces; /* the rows of the chunks before */
    int64_t lines;                /* the lines of the chunks before */
    int64_t current;              /* the material the chunks before end with (b's unknown starting one) */
    int64_t *to;                  /* b's materials by number among the merged names */
} chunk_place;

/* Merge what chunk b (the lines right after a's) says besides its rows into a, as if one pass had read both,
 * and note in `place` where b's rows go. 0 when out of memory; *stop when the merge ends here (an error:
 * a single pass would have stopped there, and its rows are not wanted). */
static int merge_chunk_notes(obj_state *a, obj_state *b, chunk_place *place, int *stop) {
    int64_t lines = a->lines;
    if (a->error) return *stop = 1;
    /* what a line-by-line reader meets on the way: skipped faces and libraries */
    for (int64_t i = 0; i < b->skipped && i < MAX_SKIPPED; i++)
        if (a->skipped + i < MAX_SKIPPED)
            a->skipped_line[a->skipped + i] = b->skipped_line[i] + lines, a->skipped_size[a->skipped + i] = b->skipped_size[i];
    a->skipped += b->skipped;
    for (size_t i = 0; i < names_count(&b->libraries); i++) {
        const char *name;
        size_t n, before = names_count(&a->libraries);
        if ((int64_t)before > a->max_libraries) break;
        name_at(&b->libraries, i, &name, &n);
        if (names_put(&a->libraries, (const unsigned char *)name, n) < 0) return 0;
        if (names_count(&a->libraries) > before) a->library_line[before] = b->library_line[i] + lines;
    }
    a->lines += b->lines;
    if (b->error) {
        a->error = b->error, a->error_line = b->error_line + lines, a->what = b->what;
        a->error_value = b->error_value, a->error_text = b->error_text;
        b->error_text.data = NULL;
        return *stop = 1;
    }
    row_errors *mine[2] = {&a->v_errors, &a->vt_errors}, *theirs[2] = {&b->v_errors, &b->vt_errors};
    for (int k = 0; k < 2; k++) {
        for (int n = 0; n < COUNTS; n++) {
            if (!mine[k]->first_line[n] && theirs[k]->first_line[n]) mine[k]->first_line[n] = theirs[k]->first_line[n] + lines;
            if (!mine[k]->bad_line[n] && theirs[k]->bad_line[n]) {
                mine[k]->bad_line[n] = theirs[k]->bad_line[n] + lines;
                mine[k]->bad_text[n] = theirs[k]->bad_text[n];
                theirs[k]->bad_text[n].data = NULL;
            }
        }
        if (theirs[k]->big_count && (!mine[k]->big_count || theirs[k]->big_count < mine[k]->big_count))
            mine[k]->big_count = theirs[k]->big_count, mine[k]->big_line = theirs[k]->big_line + lines;
    }
    /* b's materials by name among a's, b's unknown starting material as a's last */
    size_t n_names = names_count(&b->materials);
    if (!(place->to = malloc((n_names + 1) * sizeof(int64_t)))) return 0;
    for (size_t i = 0; i < n_names; i++) {
        const char *name;
        size_t n;
        name_at(&b->materials, i, &name, &n);
        if ((place->to[i] = names_put(&a->materials, (const unsigned char *)name, n)) < 0) return 0;
    }
    place->lines = lines, place->current = a->current;
    if (b->current >= 0) a->current = place->to[b->current];
    return 1;
}

/* The chunks' rows joined in order: one column each, chunk after chunk (`rows_gather`, a task a chunk). */
typedef struct {
    obj_state *states;
    chunk_place *places;
    column positions, colors, uvs, corner_v, corner_t, sizes, material, face_line; /* colors, corner_t: maybe none */
} rows_gather;

/* Copy n rows of `from` (or `fill`, where the chunk made none of that lazily made column) to `to` at row `at`,
 * and free the chunk's. */
static void place_rows(column *to, size_t at, column *from, size_t n, const void *fill) {
    if (!to->data) return;
    char *out = to->data + at * to->item;
    if (from->data) memcpy(out, from->data, n * to->item);
    else
        for (size_t i = 0; i < n; i++) memcpy(out + i * to->item, fill, to->item);
    free(from->data);
    from->data = NULL;
}

static void gather_chunk_rows(void *context, size_t i) {
    rows_gather *g = (rows_gather *)context;
    obj_state *b = &g->states[i];
    const chunk_place *at = &g->places[i];
    const double white[3] = {1.0, 1.0, 1.0};
    const int64_t none = NO_TEXTURE;
    size_t v = b->positions.len, corners = b->corner_v.len, faces = b->sizes.len;
    place_rows(&g->colors, at->v, &b->colors, v, white);
    place_rows(&g->corner_t, at->corners, &b->corner_t, corners, &none);
    place_rows(&g->positions, at->v, &b->positions, v, NULL);
    place_rows(&g->uvs, at->vt, &b->uvs, b->uvs.len, NULL);
    place_rows(&g->corner_v, at->corners, &b->corner_v, corners, NULL);
    place_rows(&g->sizes, at->faces, &b->sizes, faces, NULL);
    place_rows(&g->material, at->faces, &b->material, faces, NULL);
    place_rows(&g->face_line, at->faces, &b->face_line, faces, NULL);
    if (i == 0) return; /* the first chunk's numbers are the file's */
    int32_t *mat = (int32_t *)g->material.data + at->faces;
    for (size_t f = 0; f < faces; f++) mat[f] = mat[f] < 0 ? (int32_t)at->current : (int32_t)at->to[mat[f]];
    int64_t *line = (int64_t *)g->face_line.data + at->faces;
    for (size_t f = 0; f < faces; f++) line[f] += at->lines;
    int64_t *cv = (int64_t *)g->corner_v.data + at->corners, *ct = (int64_t *)g->corner_t.data + at->corners;
    for (size_t k = 0; k < b->relative_v.len; k++) cv[((int64_t *)b->relative_v.data)[k]] += (int64_t)at->v;
    for (size_t k = 0; k < b->relative_t.len; k++) ct[((int64_t *)b->relative_t.data)[k]] += (int64_t)at->vt;
}

/* Merge chunks 1 .. n - 1 into chunk 0, as if one pass had read them all: their notes in order, then (with
 * no error) their rows into new columns on threads. 0 when out of memory. */
static int merge_chunks(obj_state *states, int n, int threads) {
    obj_state *a = &states[0];
    if (n == 1) return 1;
    chunk_place *places = calloc((size_t)n, sizeof(chunk_place));
    if (!places) return 0;
    int ok = 1, stop = 0, merged = 1;
    for (; merged < n && ok && !stop; merged++) ok = merge_chunk_notes(a, &states[merged], &places[merged], &stop);
    if (ok && !a->error) {
        rows_gather g = {states, places};
        int any_colors = 0, any_t = 0;
        size_t total[4] = {0, 0, 0, 0}; /* v, vt, corners, faces */
        for (int i = 0; i < n; i++) {
            obj_state *b = &states[i];
            places[i].v = total[0], places[i].vt = total[1], places[i].corners = total[2], places[i].faces = total[3];
            total[0] += b->positions.len, total[1] += b->uvs.len, total[2] += b->corner_v.len, total[3] += b->sizes.len;
            any_colors |= b->colors.data != NULL, any_t |= b->corner_t.data != NULL;
        }
        ok = column_init(&g.positions, 3 * sizeof(double), total[0] + 1) && column_init(&g.uvs, 2 * sizeof(double), total[1] + 1) &&
             column_init(&g.corner_v, sizeof(int64_t), total[2] + 1) && column_init(&g.sizes, sizeof(int64_t), total[3] + 1) &&
             column_init(&g.material, sizeof(int32_t), total[3] + 1) && column_init(&g.face_line, sizeof(int64_t), total[3] + 1) &&
             (!any_colors || column_init(&g.colors, 3 * sizeof(double), total[0] + 1)) &&
             (!any_t || column_init(&g.corner_t, sizeof(int64_t), total[2] + 1));
        column *joined[8] = {&g.positions, &g.colors, &g.uvs, &g.corner_v, &g.corner_t, &g.sizes, &g.material, &g.face_line};
        column *first[8] = {&a->positions, &a->colors, &a->uvs, &a->corner_v, &a->corner_t, &a->sizes, &a->material, &a->face_line};
        size_t rows[8] = {total[0], total[0], total[1], total[2], total[2], total[3], total[3], total[3]};
        if (ok) {
            run_tasks(gather_chunk_rows, &g, (size_t)n, threads);
            for (int k = 0; k < 8; k++) joined[k]->len = joined[k]->data ? rows[k] : 0;
        }
        for (int k = 0; k < 8; k++) {
            free(first[k]->data);
            *first[k] = *joined[k]; /* none when out of memory: the caller frees what is left */
        }
    }
    for (int i = 0; i < n; i++) free(places[i].to);
    free(places);
    return ok;
}

typedef struct {
    obj_state *states;
    const unsigned char **bounds;
    int *results;
} chunks_job;

static void parse_chunk(void *context, size_t i) {
    chunks_job *j = (chunks_job *)context;
    j->results[i] = parse_lines(&j->states[i], j->bounds[i], j->bounds[i + 1]);
}

/* Where a chunk may end: just past a newline, at or after `at`, whose line does not continue. */
static const unsigned char *chunk_end(const unsigned char *at, const unsigned char *start, const unsigned char *end) {
    for (const unsigned char *p = at; p < end; p++) {
        if (*p != '\n') continue;
        const unsigned char *last = p > start && p[-1] == '\r' ? p - 1 : p; /* the line's end, before \r\n */
        if (last > start && last[-1] == '\\') continue;
        return p + 1;
    }
    return end;
}

/* at most this many chunks: four a thread, so that threads that drew lighter lines (a file's `v` lines read
 * at three times the bytes a second of its `f` lines) take more */
#define MAX_CHUNKS 1024
#define CHUNKS_PER_THREAD 4

/* past a UTF-8 byte order mark at the start (some Windows tools write one), which is no statement: read as
 * one, it hid the first line's statement */
static const unsigned char *skip_bom(const void *buf, const unsigned char *end) {
    const unsigned char *p = buf;
    return end - p >= 3 && p[0] == 0xEF && p[1] == 0xBB && p[2] == 0xBF ? p + 3 : p;
}

static PyObject *py_parse_obj(PyObject *self, PyObject *args) {
    Py_buffer data;
    long long max_libraries, threads = 1, min_chunk = 1 << 20;
    if (!PyArg_ParseTuple(args, "y*L|LL", &data, &max_libraries, &threads, &min_chunk)) return NULL;
    if (max_libraries < 0 || max_libraries > (1 << 20) || threads < 1 || min_chunk < 1) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "parse_obj needs 0 <= max_libraries <= 2^20, threads >= 1, min_chunk >= 1");
        return NULL;
    }
    const unsigned char *end = (const unsigned char *)data.buf + data.len, *start = skip_bom(data.buf, end);
    long long size = (long long)(end - start);
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    /* chunks of at least min_chunk bytes, CHUNKS_PER_THREAD a thread, cut after lines that do not continue */
    long long n = threads > 1 ? CHUNKS_PER_THREAD * threads : 1;
    if (size / n < min_chunk) n = size / min_chunk > 0 ? size / min_chunk : 1;
    if (n > MAX_CHUNKS) n = MAX_CHUNKS;
    const unsigned char *bounds[MAX_CHUNKS + 1];
    bounds[0] = start;
    int chunks = 1;
    for (long long i = 1; i < n; i++) {
        const unsigned char *cut = chunk_end(start + (size_t)size * (size_t)i / (size_t)n, start, end);
        if (cut > bounds[chunks - 1] && cut < end) bounds[chunks++] = cut;
    }
    bounds[chunks] = end;
    obj_state *states = calloc((size_t)chunks, sizeof(obj_state)); /* a few kB each: not on the stack */
    int *results = calloc((size_t)chunks, sizeof(int));
    int ok = states && results, inited = 0;
    for (; ok && inited < chunks; inited++) ok = state_init(&states[inited], max_libraries, inited > 0);
    obj_state *s = states;
    PyObject *out = NULL;
    column uv_out = {0}, ut_out = {0}, um_out = {0};
    if (!ok) {
        PyErr_NoMemory();
        goto done;
    }
    chunks_job job = {states, bounds, results};
    Py_BEGIN_ALLOW_THREADS;
    run_tasks(parse_chunk, &job, (size_t)chunks, (int)threads);
    for (int i = 0; i < chunks; i++) ok &= results[i] == 0;
    if (ok) ok = merge_chunks(states, chunks, (int)threads);
    Py_END_ALLOW_THREADS;
    if (!ok) {
        for (int i = 0; i < chunks; i++)
            if (states[i].python_error.type) {
                PyErr_Restore(states[i].python_error.type, states[i].python_error.value,
                              states[i].python_error.traceback);
                states[i].python_error.type = states[i].python_error.value = states[i].python_error.traceback = NULL;
                break;
            }
        if (!PyErr_Occurred()) PyErr_NoMemory();
        goto done;
    }
    if (!s->error && !row_error(s, &s->v_errors, 1) && !row_error(s, &s->vt_errors, 0)) check_ranges(s);
    /* faces skipped before the end (or before the error: the Python reader warned as it went) */
    PyObject *skipped = PyList_New(0);
    for (int64_t i = 0; skipped && i < s->skipped && i < MAX_SKIPPED; i++) {
        PyObject *item = Py_BuildValue("(LL)", (long long)s->skipped_line[i], (long long)s->skipped_size[i]);
        if (!item || PyList_Append(skipped, item) < 0) Py_CLEAR(skipped);
        Py_XDECREF(item);
    }
    PyObject *libraries = skipped ? names_list(&s->libraries) : NULL;
    for (Py_ssize_t i = 0; libraries && i < PyList_GET_SIZE(libraries); i++) {
        PyObject *pair = Py_BuildValue("(LO)", (long long)s->library_line[i], PyList_GET_ITEM(libraries, i));
        if (!pair) Py_CLEAR(libraries);
        else PyList_SetItem(libraries, i, pair);
    }
    if (!libraries) {
        Py_XDECREF(skipped);
        goto done;
    }
    if (s->error) {
        out = Py_BuildValue("(NLNN)", error_tuple(s), (long long)s->skipped, skipped, libraries);
        goto done;
    }
    if (unweld(s, &uv_out, &ut_out, &um_out) < 0) {
        Py_DECREF(skipped), Py_DECREF(libraries);
        PyErr_NoMemory();
        goto done;
    }
    PyObject *materials = names_list(&s->materials);
    PyObject *has_colors = PyBool_FromLong(s->colors.data != NULL);
    column *cols[] = {&s->positions, &s->colors, &s->uvs, &s->corner_v, &s->sizes, &s->material, &uv_out, &ut_out, &um_out};
    PyObject *blocks = finish_columns(cols, 9, 1);
    if (blocks && materials)
        out = Py_BuildValue("(OLNNNNN)", Py_None, (long long)s->skipped, skipped, libraries, blocks, materials,
                            has_colors);
    else
        Py_XDECREF(blocks), Py_XDECREF(skipped), Py_XDECREF(materials), Py_XDECREF(libraries), Py_XDECREF(has_colors);
done:
    free(uv_out.data), free(ut_out.data), free(um_out.data);
    for (int i = 0; states && i < inited; i++) state_free(&states[i]); /* every chunk's: merging copies, it moves nothing */
    free(states), free(results);
    PyBuffer_Release(&data);
    return out;
}

/* obj_libraries(data, max_libraries) -> [name, ...]: the MTL libraries that parse_obj(data, max_libraries)
 * names, found by the same walk over the same logical lines (continuations, comments, whitespace), only
 * with every other statement passed over and nothing stopping at a bad line: what a reader of the file
 * may open, for a caller that ships the files before the file is read (the cluster's bundles). */
static PyObject *py_obj_libraries(PyObject *self, PyObject *args) {
    Py_buffer data;
    long long max_libraries;
    if (!PyArg_ParseTuple(args, "y*L", &data, &max_libraries)) return NULL;
    if (max_libraries < 0 || max_libraries > (1 << 20)) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "obj_libraries needs 0 <= max_libraries <= 2^20");
        return NULL;
    }
    obj_state s;
    PyObject *out = NULL;
    if (!state_init(&s, max_libraries, 0)) {
        PyErr_NoMemory();
        goto done;
    }
    s.libraries_only = 1;
    int walked;
    Py_BEGIN_ALLOW_THREADS;
    const unsigned char *end = (const unsigned char *)data.buf + data.len;
    walked = parse_lines(&s, skip_bom(data.buf, end), end);
    Py_END_ALLOW_THREADS;
    if (walked < 0) {
        PyErr_NoMemory();
        goto done;
    }
    out = names_list(&s.libraries);
    /* parse_obj keeps one name past the cap, to warn of the rest: that one is not read */
    if (out && PyList_GET_SIZE(out) > max_libraries && PyList_SetSlice(out, max_libraries, PY_SSIZE_T_MAX, NULL) < 0)
        Py_CLEAR(out);
done:
    state_free(&s);
    PyBuffer_Release(&data);
    return out;
}
