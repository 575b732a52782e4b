package eventkg

// Request and response types of kg_api (docs/openapi.json) and the planner
// (docs/openapi-planner.json), written by hand and checked against both documents by
// types_test.go: every field of every schema, its JSON type, and its nullability.

// Dataset is one of the benchmarks the graph was mined from.
type Dataset string

const (
	Alfred  Dataset = "alfred"
	R2R     Dataset = "r2r"
	Reverie Dataset = "reverie"
)

// Mode of a retrieval: fused searches every dataset, separate one dataset's own index.
type Mode string

const (
	Fused    Mode = "fused"
	Separate Mode = "separate"
)

// ---- kg_api ----

// RetrieveRequest: zero K, Successors and Mode mean the service's defaults (5, 5, fused). One type
// for the document's two shapes (RetrieveFused, RetrieveSeparate): Dataset is left empty (omitted)
// with fused and set with separate.
type RetrieveRequest struct {
	Text       string  `json:"text"`
	K          int     `json:"k,omitempty"`
	Mode       Mode    `json:"mode,omitempty"`
	Dataset    Dataset `json:"dataset,omitempty"`
	Successors *int    `json:"successors,omitempty"` // a pointer: 0 successors is a valid ask
	Ends       bool    `json:"ends,omitempty"`       // each hit's concept's end knowledge (Hit.Ends)
}

type BatchRetrieveRequest struct {
	Queries []RetrieveRequest `json:"queries"`
}

// StartRequest: one type for the shapes StartFused and StartSeparate, like RetrieveRequest.
type StartRequest struct {
	Task    string  `json:"task"`
	K       int     `json:"k,omitempty"`
	Mode    Mode    `json:"mode,omitempty"`
	Dataset Dataset `json:"dataset,omitempty"`
	Chains  bool    `json:"chains,omitempty"`
}

type EventRef struct {
	UID     string   `json:"uid"`
	Text    string   `json:"text"`
	Dataset Dataset  `json:"dataset"`
	Action  *string  `json:"action"`
	Args    []string `json:"args"`
}

type EventDetail struct {
	UID       string   `json:"uid"`
	Text      string   `json:"text"`
	Dataset   Dataset  `json:"dataset"`
	Action    *string  `json:"action"`
	Args      []string `json:"args"`
	Norm      string   `json:"norm"`
	Concept   *string  `json:"concept"`
	Frequency int      `json:"frequency"`
}

type Transition struct {
	Event       EventRef `json:"event"`
	Count       int      `json:"count"`
	Probability float64  `json:"probability"`
}

type Hit struct {
	Event      EventRef     `json:"event"`
	Score      float64      `json:"score"`
	Successors []Transition `json:"successors"`
	Ends       *EndsNear    `json:"ends"` // nil unless the request asked for it
}

// EndObject is an object class where steps end: how many, and their share of the known ones.
type EndObject struct {
	Name  string  `json:"name"`
	Count int     `json:"count"`
	Share float64 `json:"share"`
}

// EndsNear is what an event or concept looks like when it is done (ENDS_NEAR and durations).
type EndsNear struct {
	Concept        *string     `json:"concept"`
	Known          int         `json:"known"`
	Source         *string     `json:"source"`
	DurationMean   *float64    `json:"duration_mean"`
	DurationCounts []int       `json:"duration_counts"`
	Objects        []EndObject `json:"objects"`
}

type RetrieveResponse struct {
	Hits []Hit `json:"hits"`
}

type BatchRetrieveResponse struct {
	Results []RetrieveResponse `json:"results"`
}

type TaskRef struct {
	UID      string  `json:"uid"`
	Dataset  Dataset `json:"dataset"`
	Split    string  `json:"split"`
	SourceID string  `json:"source_id"`
	Text     string  `json:"text"`
	NSteps   int     `json:"n_steps"`
}

type TaskDetail struct {
	UID      string  `json:"uid"`
	Dataset  Dataset `json:"dataset"`
	Split    string  `json:"split"`
	SourceID string  `json:"source_id"`
	Text     string  `json:"text"`
	NSteps   int     `json:"n_steps"`
	Scan     *string `json:"scan"`
	TaskType *string `json:"task_type"`
	Scene    *string `json:"scene"`
}

type TaskStep struct {
	I     int      `json:"i"`
	Text  string   `json:"text"`
	Event EventRef `json:"event"`
}

type StartHit struct {
	Task     TaskRef     `json:"task"`
	Score    float64     `json:"score"`
	First    *TaskStep   `json:"first"`
	TaskType *string     `json:"task_type"`
	Scene    *string     `json:"scene"`
	Chain    []ChainStep `json:"chain"`
}

// ChainStep is one step of a task's chain, with the step's own ALFRED subgoal.
type ChainStep struct {
	I      int      `json:"i"`
	Text   string   `json:"text"`
	Action *string  `json:"action"`
	Args   []string `json:"args"`
	Event  string   `json:"event"`
}

// TaskChain is a task with its whole chain of steps (GET /v1/tasks).
type TaskChain struct {
	UID      string      `json:"uid"`
	Dataset  Dataset     `json:"dataset"`
	Split    string      `json:"split"`
	SourceID string      `json:"source_id"`
	Text     string      `json:"text"`
	NSteps   int         `json:"n_steps"`
	Scan     *string     `json:"scan"`
	TaskType *string     `json:"task_type"`
	Scene    *string     `json:"scene"`
	Steps    []ChainStep `json:"steps"`
}

// TaskPage is one page of GET /v1/tasks: pass Next as `after` for the next one (nil on the last).
type TaskPage struct {
	Tasks []TaskChain `json:"tasks"`
	Next  *string     `json:"next"`
	Load  *LoadRef    `json:"load"`
}

// TaskPlan is a task as a plan model counts it (GET /v1/plans): each step's subgoal as
// [action, arg, ...], in step order.
type TaskPlan struct {
	UID      string     `json:"uid"`
	Text     string     `json:"text"`
	TaskType *string    `json:"task_type"`
	Scene    *string    `json:"scene"`
	Plan     [][]string `json:"plan"`
}

// PlanPage is one page of GET /v1/plans: pass Next as `after` for the next one (nil on the last).
type PlanPage struct {
	Plans []TaskPlan `json:"plans"`
	Next  *string    `json:"next"`
	Load  *LoadRef   `json:"load"`
}

type StartResponse struct {
	Hits []StartHit `json:"hits"`
}

type EventResponse struct {
	Event        EventDetail  `json:"event"`
	Successors   []Transition `json:"successors"`
	Predecessors []Transition `json:"predecessors"`
	Ends         EndsNear     `json:"ends"`
}

type TaskResponse struct {
	Task  TaskDetail `json:"task"`
	Steps []TaskStep `json:"steps"`
}

type ConceptRef struct {
	UID     string  `json:"uid"`
	Dataset Dataset `json:"dataset"`
	Key     string  `json:"key"`
	Action  *string `json:"action"`
	NEvents *int    `json:"n_events"`
}

type ConceptTransition struct {
	Concept     ConceptRef `json:"concept"`
	Count       int        `json:"count"`
	Probability float64    `json:"probability"`
}

type ConceptNextResponse struct {
	Concept    ConceptRef          `json:"concept"`
	OutCount   int                 `json:"out_count"`
	Successors []ConceptTransition `json:"successors"`
}

type ConceptEndsResponse struct {
	Concept ConceptRef `json:"concept"`
	Ends    EndsNear   `json:"ends"`
}

type ModelInfo struct {
	Name           string  `json:"name"`
	Dimension      int     `json:"dimension"`
	IndexDimension *int    `json:"index_dimension"`
	GraphModel     *string `json:"graph_model"`
}

type DatasetStats struct {
	Tasks     int      `json:"tasks"`
	Events    int      `json:"events"`
	MeanSteps *float64 `json:"mean_steps"`
	DAvg      *float64 `json:"d_avg"`
	Source    string   `json:"source"`
}

type StatsResponse struct {
	Labels        map[string]int          `json:"labels"`
	Relationships map[string]int          `json:"relationships"`
	Model         ModelInfo               `json:"model"`
	Datasets      map[string]DatasetStats `json:"datasets"`
	Loads         []LoadRef               `json:"loads"`
}

// LoadRef is one (:Load) node: which dataset, split and environments a build read (the graph's provenance).
type LoadRef struct {
	UID        string  `json:"uid"`
	Dataset    *string `json:"dataset"`
	Split      *string `json:"split"`
	Status     *string `json:"status"`
	FinishedAt *string `json:"finished_at"`
	// Environments are ALFRED floor plans or Matterport3D scans; nil when the load did not record them.
	Environments []string `json:"environments"`
}

// Readiness of either service: Status is "ready" or "unavailable", Checks says why.
type Readiness struct {
	Status string            `json:"status"`
	Checks map[string]string `json:"checks"`
}

type Health struct {
	Status string `json:"status"`
}

// ErrorDetail is the body of every error answer, {"error": {...}}.
type ErrorDetail struct {
	Code    string       `json:"code"`
	Message string       `json:"message"`
	Fields  []FieldError `json:"fields"`
}

type ErrorResponse struct {
	Error ErrorDetail `json:"error"`
}

// FieldError names one offending field of a 422 answer.
type FieldError struct {
	Loc  []any  `json:"loc"`
	Msg  string `json:"msg"`
	Type string `json:"type,omitempty"`
}

// ---- planner ----

type PlanMode string

const (
	PlanD PlanMode = "planD"
	PlanS PlanMode = "planS"
	PlanF PlanMode = "planF"
)

type PolicyName string

const (
	PolicyKG  PolicyName = "kg"
	PolicyLLM PolicyName = "llm"
)

type Subtask struct {
	Text   string   `json:"text"`
	Action *string  `json:"action,omitempty"`
	Args   []string `json:"args,omitempty"`
}

// PlanRequest: zero values mean the planner's defaults (planF, alfred, k 5, its default policy).
type PlanRequest struct {
	Task        string     `json:"task"`
	Caption     *string    `json:"caption,omitempty"`
	History     []Subtask  `json:"history,omitempty"`
	LastSubtask *Subtask   `json:"last_subtask,omitempty"`
	Mode        PlanMode   `json:"mode,omitempty"`
	Dataset     Dataset    `json:"dataset,omitempty"`
	K           int        `json:"k,omitempty"`
	Policy      PolicyName `json:"policy,omitempty"`
	Scene       *string    `json:"scene,omitempty"`
}

type ReplanRequest struct {
	Task            string     `json:"task"`
	Caption         *string    `json:"caption,omitempty"`
	History         []Subtask  `json:"history,omitempty"`
	LastSubtask     *Subtask   `json:"last_subtask,omitempty"`
	Mode            PlanMode   `json:"mode,omitempty"`
	Dataset         Dataset    `json:"dataset,omitempty"`
	K               int        `json:"k,omitempty"`
	Policy          PolicyName `json:"policy,omitempty"`
	Scene           *string    `json:"scene,omitempty"`
	FailedSubtask   Subtask    `json:"failed_subtask"`
	EarlierFailures []Subtask  `json:"earlier_failures,omitempty"`
	Reason          string     `json:"reason"`
}

type Candidate struct {
	Text       string   `json:"text"`
	Action     *string  `json:"action"`
	Args       []string `json:"args"`
	Score      float64  `json:"score"`
	Count      int      `json:"count"`
	Via        string   `json:"via"`
	Similarity float64  `json:"similarity"`
	Dataset    Dataset  `json:"dataset"`
}

type PlanResponse struct {
	Subtask        *Subtask       `json:"subtask"`
	Done           bool           `json:"done"`
	Candidates     []Candidate    `json:"candidates"`
	Policy         string         `json:"policy"`
	Mode           PlanMode       `json:"mode"`
	Fallback       bool           `json:"fallback"`
	FallbackReason *string        `json:"fallback_reason"`
	LatencyMS      float64        `json:"latency_ms"`
	Grounding      map[string]any `json:"grounding"`
}
