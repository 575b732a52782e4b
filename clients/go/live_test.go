package eventkg

// Against live services started by tests/integration/clients (a real kg_api and planner over a
// real Neo4j holding a small graph built by the project's ingest). The graph's truth, read with
// Cypher independently of the services, comes in the JSON file named by EVENTKG_TEST_FACTS.
// Without EVENTKG_KG_API_URL these tests skip (the pytest that runs them fails on a skip).

import (
	"context"
	"encoding/json"
	"errors"
	"net/http"
	"os"
	"reflect"
	"regexp"
	"strconv"
	"strings"
	"testing"
	"time"
)

type link struct {
	UID   string `json:"uid"`
	Count int    `json:"count"`
}

type facts struct {
	Event struct {
		UID          string `json:"uid"`
		Text         string `json:"text"`
		Successors   []link `json:"successors"`
		Predecessors []link `json:"predecessors"`
	} `json:"event"`
	Task struct {
		UID   string `json:"uid"`
		Text  string `json:"text"`
		Steps []struct {
			I     int    `json:"i"`
			Text  string `json:"text"`
			Event string `json:"event"`
		} `json:"steps"`
	} `json:"task"`
	Concept struct {
		Key        string  `json:"key"`
		Dataset    Dataset `json:"dataset"`
		Successors []link  `json:"successors"`
		Ends       []struct {
			Name  string `json:"name"`
			Count int    `json:"count"`
		} `json:"ends"`
	} `json:"concept"`
	Labels  map[string]int `json:"labels"`
	R2RText string         `json:"r2r_text"`
}

type live struct {
	kg      *KgAPI
	planner *Planner
	facts   facts
	kgURL   string
	downURL string
	key     string
}

func setup(t *testing.T) live {
	t.Helper()
	kgURL := os.Getenv("EVENTKG_KG_API_URL")
	if kgURL == "" {
		t.Skip("EVENTKG_KG_API_URL not set: run through tests/integration/clients")
	}
	raw, err := os.ReadFile(os.Getenv("EVENTKG_TEST_FACTS"))
	if err != nil {
		t.Fatal(err)
	}
	var f facts
	if err := json.Unmarshal(raw, &f); err != nil {
		t.Fatal(err)
	}
	key := os.Getenv("EVENTKG_API_KEY")
	return live{
		kg:      NewKgAPI(kgURL, WithAPIKey(key), WithTimeout(30*time.Second)),
		planner: NewPlanner(os.Getenv("EVENTKG_PLANNER_URL"), WithTimeout(30*time.Second)),
		facts:   f, kgURL: kgURL, downURL: os.Getenv("EVENTKG_DOWN_KG_API_URL"), key: key,
	}
}

func links(ts []Transition) map[string]int {
	m := map[string]int{}
	for _, t := range ts {
		m[t.Event.UID] = t.Count
	}
	return m
}

func linkMap(ls []link) map[string]int {
	m := map[string]int{}
	for _, l := range ls {
		m[l.UID] = l.Count
	}
	return m
}

func TestLiveKgAPI(t *testing.T) {
	l := setup(t)
	ctx := context.Background()
	f := l.facts

	t.Run("ready", func(t *testing.T) {
		r, err := l.kg.Ready(ctx)
		if err != nil || r.Status != "ready" {
			t.Fatalf("%v %+v", err, r)
		}
	})
	t.Run("retrieve finds an event by its own text, with its successors", func(t *testing.T) {
		succ := 5
		r, err := l.kg.Retrieve(ctx, RetrieveRequest{Text: f.Event.Text, K: 3, Successors: &succ})
		if err != nil {
			t.Fatal(err)
		}
		if len(r.Hits) != 3 || r.Hits[0].Event.UID != f.Event.UID || r.Hits[0].Score < 0.99 {
			t.Fatalf("%+v", r.Hits)
		}
		truth := linkMap(f.Event.Successors)
		for i, s := range r.Hits[0].Successors {
			if truth[s.Event.UID] != s.Count || s.Count != f.Event.Successors[i].Count {
				t.Errorf("successor %d %s: count %d, truth %d", i, s.Event.UID, s.Count, truth[s.Event.UID])
			}
		}
		if len(r.Hits[0].Successors) != min(5, len(f.Event.Successors)) {
			t.Errorf("%d successors", len(r.Hits[0].Successors))
		}
	})
	t.Run("retrieve separate returns only the dataset's events", func(t *testing.T) {
		r, err := l.kg.Retrieve(ctx, RetrieveRequest{Text: f.R2RText, K: 5, Mode: Separate, Dataset: R2R})
		if err != nil {
			t.Fatal(err)
		}
		for _, h := range r.Hits {
			if h.Event.Dataset != R2R {
				t.Errorf("%+v", h.Event)
			}
		}
		if len(r.Hits) != 5 || r.Hits[0].Event.Text != f.R2RText {
			t.Errorf("%+v", r.Hits)
		}
	})
	t.Run("retrieve batch keeps the order", func(t *testing.T) {
		r, err := l.kg.RetrieveBatch(ctx, []RetrieveRequest{{Text: f.Event.Text, K: 1}, {Text: f.R2RText, K: 2, Mode: Separate, Dataset: R2R}})
		if err != nil {
			t.Fatal(err)
		}
		if len(r.Results) != 2 || r.Results[0].Hits[0].Event.UID != f.Event.UID || len(r.Results[1].Hits) != 2 {
			t.Fatalf("%+v", r)
		}
	})
	t.Run("retrieve start finds the task and its first subtask", func(t *testing.T) {
		r, err := l.kg.RetrieveStart(ctx, StartRequest{Task: f.Task.Text, K: 3, Mode: Separate, Dataset: Alfred})
		if err != nil {
			t.Fatal(err)
		}
		for _, h := range r.Hits {
			if h.Task.UID == f.Task.UID {
				if h.First == nil || h.First.Event.UID != f.Task.Steps[0].Event {
					t.Fatalf("first %+v", h.First)
				}
				return
			}
		}
		t.Fatalf("task not among %+v", r.Hits)
	})
	t.Run("event", func(t *testing.T) {
		r, err := l.kg.Event(ctx, f.Event.UID, 1000)
		if err != nil {
			t.Fatal(err)
		}
		if !reflect.DeepEqual(links(r.Successors), linkMap(f.Event.Successors)) ||
			!reflect.DeepEqual(links(r.Predecessors), linkMap(f.Event.Predecessors)) {
			t.Fatalf("%+v", r)
		}
	})
	t.Run("task with slashes in its uid", func(t *testing.T) {
		r, err := l.kg.Task(ctx, f.Task.UID)
		if err != nil {
			t.Fatal(err)
		}
		if len(r.Steps) != len(f.Task.Steps) {
			t.Fatalf("%d steps, truth %d", len(r.Steps), len(f.Task.Steps))
		}
		for i, s := range r.Steps {
			w := f.Task.Steps[i]
			if s.I != w.I || s.Text != w.Text || s.Event.UID != w.Event {
				t.Errorf("step %d: %+v, truth %+v", i, s, w)
			}
		}
	})
	t.Run("concept next", func(t *testing.T) {
		r, err := l.kg.ConceptNext(ctx, f.Concept.Key, f.Concept.Dataset, 1000)
		if err != nil {
			t.Fatal(err)
		}
		got, total := map[string]int{}, 0
		for _, s := range r.Successors {
			got[s.Concept.UID] = s.Count
		}
		for _, s := range f.Concept.Successors {
			total += s.Count
		}
		if !reflect.DeepEqual(got, linkMap(f.Concept.Successors)) || r.OutCount != total {
			t.Fatalf("%+v", r)
		}
	})
	t.Run("concept ends", func(t *testing.T) {
		r, err := l.kg.ConceptEnds(ctx, f.Concept.Key, f.Concept.Dataset)
		if err != nil {
			t.Fatal(err)
		}
		if r.Concept.Key != f.Concept.Key || r.Ends.Known == 0 || len(r.Ends.Objects) != len(f.Concept.Ends) {
			t.Fatalf("%+v", r)
		}
		for i, o := range r.Ends.Objects {
			if o.Name != f.Concept.Ends[i].Name || o.Count != f.Concept.Ends[i].Count {
				t.Fatalf("object %d: %+v, truth %+v", i, o, f.Concept.Ends[i])
			}
		}
		hits, err := l.kg.Retrieve(ctx, RetrieveRequest{Text: f.Event.Text, K: 2, Ends: true})
		if err != nil {
			t.Fatal(err)
		}
		for _, h := range hits.Hits {
			if h.Ends == nil || h.Ends.Concept == nil {
				t.Fatalf("hit without ends: %+v", h)
			}
		}
		if _, err := l.kg.ConceptEnds(ctx, "NoSuchAction nothing", Alfred); !errors.Is(err, ErrNotFound) {
			t.Fatalf("%v", err)
		}
	})
	t.Run("stats", func(t *testing.T) {
		r, err := l.kg.Stats(ctx)
		if err != nil {
			t.Fatal(err)
		}
		for label, n := range f.Labels {
			if r.Labels[label] != n {
				t.Errorf("%s: %d, truth %d", label, r.Labels[label], n)
			}
		}
	})
	t.Run("422 names the field", func(t *testing.T) {
		_, err := l.kg.Retrieve(ctx, RetrieveRequest{Text: "go to the kitchen", Mode: Separate})
		var e *Error
		if !errors.Is(err, ErrBadInput) || !errors.As(err, &e) || e.Code != "bad_input" {
			t.Fatalf("%v", err)
		}
		named := false
		for _, fe := range e.Fields {
			named = named || fe.Path() == "body.dataset"
		}
		if !named {
			t.Errorf("fields %+v", e.Fields)
		}
	})
	t.Run("404", func(t *testing.T) {
		_, err := l.kg.Event(ctx, "alfred:e:0000000000000000", 0)
		if !errors.Is(err, ErrNotFound) {
			t.Fatalf("%v", err)
		}
		_, err = l.kg.ConceptNext(ctx, "NoSuchAction nothing", Alfred, 0)
		if !errors.Is(err, ErrNotFound) {
			t.Fatalf("%v", err)
		}
	})
	t.Run("401 without the key", func(t *testing.T) {
		_, err := NewKgAPI(l.kgURL, WithRetries(0)).Stats(ctx)
		if !errors.Is(err, ErrUnauthorized) {
			t.Fatalf("%v", err)
		}
	})
	t.Run("timeout per attempt", func(t *testing.T) {
		c := NewKgAPI(l.kgURL, WithAPIKey(l.key), WithTimeout(time.Millisecond), WithRetries(1), WithBackoff(time.Millisecond, time.Millisecond))
		qs := make([]RetrieveRequest, 64)
		for i := range qs {
			qs[i] = RetrieveRequest{Text: "walk " + strconv.Itoa(i) + " steps"}
		}
		_, err := c.RetrieveBatch(ctx, qs)
		if !errors.Is(err, ErrUnavailable) || !strings.Contains(err.Error(), "after 2 attempts") {
			t.Fatalf("%v", err)
		}
	})
}

var storeErrorsRe = regexp.MustCompile(`(?m)^kg_api_store_errors_total\{[^}]*\} (\S+)$`)

func storeErrors(t *testing.T, url string) float64 {
	resp, err := http.Get(url + "/metrics")
	if err != nil {
		t.Fatal(err)
	}
	defer resp.Body.Close()
	var b strings.Builder
	buf := make([]byte, 1<<16)
	for {
		n, err := resp.Body.Read(buf)
		b.Write(buf[:n])
		if err != nil {
			break
		}
	}
	total := 0.0
	for _, m := range storeErrorsRe.FindAllStringSubmatch(b.String(), -1) {
		v, _ := strconv.ParseFloat(m[1], 64)
		total += v
	}
	return total
}

func TestLiveKgAPIWithoutNeo4j(t *testing.T) {
	l := setup(t)
	ctx := context.Background()
	t.Run("503 retried with Retry-After then ErrUnavailable", func(t *testing.T) {
		before := storeErrors(t, l.downURL)
		t0 := time.Now()
		_, err := NewKgAPI(l.downURL, WithRetries(2), WithBackoff(10*time.Millisecond, 300*time.Millisecond)).Stats(ctx)
		var e *Error
		if !errors.Is(err, ErrUnavailable) || !errors.As(err, &e) || e.Status != 503 || e.RetryAfter != 1 || e.Code != "store_unavailable" {
			t.Fatalf("%v", err)
		}
		if d := time.Since(t0); d < 550*time.Millisecond {
			t.Errorf("two waits of min(Retry-After 1 s, cap 300 ms) took %s", d)
		}
		if n := storeErrors(t, l.downURL) - before; n != 3 {
			t.Errorf("%v requests reached the service, want 3", n)
		}
	})
	t.Run("ready answers unavailable", func(t *testing.T) {
		r, err := NewKgAPI(l.downURL).Ready(ctx)
		if err != nil || r.Status != "unavailable" {
			t.Fatalf("%v %+v", err, r)
		}
	})
	t.Run("unreachable", func(t *testing.T) {
		_, err := NewKgAPI("http://127.0.0.1:9", WithRetries(1), WithBackoff(time.Millisecond, time.Millisecond)).Stats(ctx)
		var e *Error
		if !errors.Is(err, ErrUnavailable) || !errors.As(err, &e) || e.Status != 0 {
			t.Fatalf("%v", err)
		}
	})
	t.Run("context cancellation stops the retries", func(t *testing.T) {
		ctx, cancel := context.WithTimeout(ctx, 200*time.Millisecond)
		defer cancel()
		t0 := time.Now()
		_, err := NewKgAPI(l.downURL, WithRetries(10)).Stats(ctx)
		if !errors.Is(err, context.DeadlineExceeded) || time.Since(t0) > 2*time.Second {
			t.Fatalf("%v after %s", err, time.Since(t0))
		}
	})
}

func TestLivePlanner(t *testing.T) {
	l := setup(t)
	ctx := context.Background()
	const task = "Put a heated apple in the fridge."
	t.Run("ready", func(t *testing.T) {
		r, err := l.planner.Ready(ctx)
		if err != nil || r.Status != "ready" {
			t.Fatalf("%v %+v", err, r)
		}
	})
	t.Run("plan next then replan", func(t *testing.T) {
		first, err := l.planner.PlanNext(ctx, PlanRequest{Task: task, Mode: PlanS, Dataset: Alfred, Policy: PolicyKG})
		if err != nil || first.Done || first.Subtask == nil || len(first.Candidates) == 0 {
			t.Fatalf("%v %+v", err, first)
		}
		for _, c := range first.Candidates {
			if c.Dataset != Alfred {
				t.Errorf("planS candidate from %s", c.Dataset)
			}
		}
		other, err := l.planner.Replan(ctx, ReplanRequest{Task: task, Mode: PlanS, Dataset: Alfred, Policy: PolicyKG,
			FailedSubtask: *first.Subtask, Reason: "r_below_threshold"})
		if err != nil || other.Subtask == nil || other.Subtask.Text == first.Subtask.Text {
			t.Fatalf("%v %+v", err, other)
		}
	})
	t.Run("422 names the field", func(t *testing.T) {
		_, err := l.planner.PlanNext(ctx, PlanRequest{Task: task, K: 51})
		var e *Error
		if !errors.Is(err, ErrBadInput) || !errors.As(err, &e) || len(e.Fields) == 0 || e.Fields[0].Path() != "body.k" {
			t.Fatalf("%v", err)
		}
	})
}

func TestLivePlannerWithoutKgAPI(t *testing.T) {
	l := setup(t)
	ctx := context.Background()
	down := os.Getenv("EVENTKG_DOWN_PLANNER_URL")
	t.Run("ready answers unavailable", func(t *testing.T) {
		r, err := NewPlanner(down).Ready(ctx)
		if err != nil || r.Status != "unavailable" || !strings.Contains(r.Checks["kg_api"], "unreachable") {
			t.Fatalf("%v %+v", err, r)
		}
	})
	t.Run("503 with the planner's code and Retry-After", func(t *testing.T) {
		_, err := NewPlanner(down, WithRetries(1), WithBackoff(time.Millisecond, 50*time.Millisecond)).
			PlanNext(ctx, PlanRequest{Task: "Put a heated apple in the fridge.", Mode: PlanS})
		var e *Error
		if !errors.Is(err, ErrUnavailable) || !errors.As(err, &e) || e.Code != "kg_api_unavailable" || e.RetryAfter != 5 {
			t.Fatalf("%v", err)
		}
	})
	t.Run("unknown routes: 404 in either envelope", func(t *testing.T) {
		_, err := NewKgAPI(l.kgURL+"/nope", WithAPIKey(l.key)).Stats(ctx)
		var e *Error
		if !errors.Is(err, ErrNotFound) || !errors.As(err, &e) || e.Code != "not_found" {
			t.Fatalf("%v", err)
		}
		_, err = NewPlanner(os.Getenv("EVENTKG_PLANNER_URL")+"/nope").PlanNext(ctx, PlanRequest{Task: "Put a heated apple in the fridge."})
		if !errors.Is(err, ErrNotFound) || !errors.As(err, &e) || !strings.Contains(e.Message, "Not Found") {
			t.Fatalf("%v", err)
		}
	})
}

func TestParseErrorBothEnvelopes(t *testing.T) {
	e := parseError(404, []byte(`{"error":{"code":"not_found","message":"no event"}}`), "GET /v1/events/x")
	if e.Code != "not_found" || e.Message != "no event" || !errors.Is(e, ErrNotFound) {
		t.Errorf("%+v", e)
	}
	e = parseError(405, []byte(`{"detail":"Method Not Allowed"}`), "GET /v1/plan/next")
	if e.Message != "Method Not Allowed" || !errors.Is(e, ErrService) {
		t.Errorf("%+v", e)
	}
	e = parseError(422, []byte(`{"detail":[{"loc":["body","k"],"msg":"too big","type":"less_than_equal"}]}`), "POST /v1/plan/next")
	if len(e.Fields) != 1 || e.Fields[0].Path() != "body.k" || !errors.Is(e, ErrBadInput) {
		t.Errorf("%+v", e)
	}
}
